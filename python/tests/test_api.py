"""Construction, shapes and dtypes of everything the package returns."""

import numpy as np
import pytest

import cuniform


def test_kinds_and_version():
    kinds = cuniform.controller_kinds()
    assert {"mppi", "log_mppi", "svg_mppi", "cu_mppi", "cu_log_mppi"} <= set(kinds)
    assert isinstance(cuniform.__version__, str)


def test_vehicle_kwargs_toml_and_builtin(tmp_path, car):
    v = cuniform.Vehicle("bicycle", wheelbase=0.5, speed=1.5, min=-25, max=25, count=11, horizon=2.0)
    assert v.dt == pytest.approx(0.2) and v.steps == 10 and v.dims == 1
    assert "bicycle" in v.describe().lower()
    f = tmp_path / "v.toml"
    f.write_text(v.to_toml())
    w = cuniform.Vehicle.from_toml(f)
    assert w.steps == v.steps and w.describe() == v.describe()
    assert cuniform.Vehicle.from_toml(str(f)).dims == 1
    assert cuniform.Vehicle.from_toml_str(v.to_toml()).steps == 10
    speed = cuniform.Vehicle("bicycle", wheelbase=0.5, speeds=[-1.0, 1.0, 2.0], min=-25, max=25, count=11)
    assert speed.dims == 2
    assert car.steps == 15


def test_bank(car, bank):
    assert len(bank) == 1000 and bank.steps == 15 and bank.dims == 1
    assert bank.dt == pytest.approx(0.2)
    assert "1000" in repr(bank)


def test_command_shapes_and_dtypes(ctl):
    assert ctl.status is None
    u = ctl.command(np.zeros(3))
    assert u.dtype == np.float64 and u.shape == (1,)
    assert abs(u[0]) <= np.radians(30) + 1e-9
    assert ctl.status == "optimal"
    assert ctl.speed == pytest.approx(1.0)
    traj = ctl.optimal_trajectory()
    assert traj.dtype == np.float64 and traj.shape == (16, 3)
    np.testing.assert_allclose(traj[0], 0.0, atol=1e-9)
    uu = ctl.optimal_controls()
    assert uu.shape == (15, 1) and uu[0, 0] == pytest.approx(u[0])
    s = ctl.samples()
    assert s.dtype == np.float64 and s.shape == (300, 16, 3)
    c = ctl.candidates()
    assert c is not None and c.shape[1:] == (16, 3) and c.shape[0] >= 300
    d = ctl.diagnostics()
    assert d["rollouts"] > 0 and not d["all_collided"] and d["timing"]["total_ns"] > 0
    # Lists, tuples and strided arrays are accepted as states.
    assert ctl.command([0.0, 0.0, 0.0]).shape == (1,)
    assert ctl.command((0.0, 0.0, 0.0)).shape == (1,)
    assert ctl.command(np.zeros((3, 2))[:, 0]).shape == (1,)


def test_speed_vehicle_commands_two_controls():
    v = cuniform.Vehicle("bicycle", wheelbase=0.5, speeds=[-1.0, 1.0, 2.0], min=-25, max=25, count=11)
    c = cuniform.Controller("mppi", vehicle=v, samples=200)
    c.set_obstacles(np.zeros((0, 3)), origin=(-5, -5), size=(10, 10))
    c.set_goal([3.0, 0.0, 0.0])
    u = c.command(np.zeros(3))
    assert u.shape == (2,) and -1.0 <= u[1] <= 2.0
    assert c.candidates() is None
    assert c.optimal_controls().shape == (15, 2)
    nxt = c.plant_step(np.zeros(3), u, 0.1)
    assert nxt.shape == (3,) and nxt.dtype == np.float64


def test_costmap_objects():
    grid = np.zeros((80, 100), dtype=bool)
    grid[40:44, 60:64] = True
    cm = cuniform.Costmap.from_occupancy(grid, origin=(-1.0, -2.0), resolution=0.05)
    assert cm.shape == (80, 100) and cm.resolution == pytest.approx(0.05)
    assert cm.origin == pytest.approx((-1.0, -2.0))
    costs = cm.costs()
    assert costs.dtype == np.float32 and costs.shape == (80, 100)
    # Row = y: the occupied block is at x = -1 + 62 * 0.05, y = -2 + 42 * 0.05.
    assert cm.cost_at(-1.0 + 62.05 * 0.05, -2.0 + 42.05 * 0.05) == pytest.approx(1.0)
    assert cm.cost_at(-0.9, -1.9) == 0.0
    # A float grid with a threshold and unknown (NaN) cells.
    f = np.where(grid, 0.9, 0.1)
    f[0, 0] = np.nan
    cf = cuniform.Costmap.from_occupancy(f, (-1.0, -2.0), 0.05, threshold=0.5)
    np.testing.assert_array_equal(cf.costs()[10:, 10:], costs[10:, 10:])
    circ = cuniform.Costmap.from_circles([[0.0, 0.0, 0.5]], origin=(-2, -2), size=(4, 4))
    assert circ.shape == (80, 80) and circ.cost_at(0.0, 0.0) == 1.0
    scene, start, goal = cuniform.Costmap.bench_scene()
    assert scene.shape == (240, 240) and start.shape == (3,) and goal[0] == 9.0


def test_set_costmap_and_path(car, bank):
    c = cuniform.Controller("cu_mppi", vehicle=car, bank=bank, samples=200, cu_samples=200)
    grid = np.zeros((160, 200), dtype=bool)
    grid[75:85, 70:80] = True  # a block at x 1.5..2.0, y -0.25..0.25
    c.set_costmap(grid, origin=(-2.0, -4.0), resolution=0.05)
    c.set_goal((4.0, 0.0, 0.0))
    c.command(np.zeros(3))
    assert c.status == "optimal"
    c.set_path(np.array([[0.0, 0.0], [2.0, 1.0], [4.0, 1.0]]), weight=2.0)
    c.command(np.zeros(3))
    c.set_path(None)
    c.command(np.zeros(3))
    cm = cuniform.Costmap.from_circles(np.zeros((0, 3)), (-3, -3), (6, 6))
    c.set_map(cm)
    c.reset()
    c.command(np.zeros(3))
    assert c.status == "optimal"


def test_config_file_and_cost_file(tmp_path, car, bank):
    cfg = tmp_path / "c.toml"
    cfg.write_text('kind = "mppi"\nseed = 4\n[mppi]\nsamples = 150\n')
    c = cuniform.Controller(config=cfg)
    assert c.kind == "mppi"
    cost = tmp_path / "cost.toml"
    cost.write_text('[[cost]]\nkind = "goal"\n[[cost]]\nkind = "obstacle"\n')
    c = cuniform.Controller("cu_mppi", config=cfg, vehicle=car, bank=bank, cost=cost, cu_samples=100)
    assert c.kind == "cu_mppi"
    c.set_obstacles([[1.5, 0.0, 0.3]], (-2, -2), (6, 4))
    c.set_goal((3.0, 0.0, 0.0))
    assert c.command([0.0, 0.0, 0.0]).shape == (1,)


def test_infeasible_status_is_reported(car, bank):
    c = cuniform.Controller("cu_mppi", vehicle=car, bank=bank, samples=100, cu_samples=100)
    # The robot sits inside an obstacle: every sample collides, the fallback is reported.
    c.set_obstacles([[0.0, 0.0, 2.0]], (-3, -3), (6, 6))
    c.set_goal((2.5, 0.0, 0.0))
    u = c.command(np.zeros(3))
    assert c.status == "infeasible"
    assert np.all(np.isfinite(u))
