"""Closed loops to a goal: the simulator, a Python loop, and a vehicle prepared from Python."""

import numpy as np

import cuniform

OBSTACLES = np.array([[2.0, 0.3, 0.4]])


def test_simulate_reaches_goal(car, bank):
    c = cuniform.Controller("cu_mppi", vehicle=car, bank=bank, samples=300, cu_samples=300)
    ep = cuniform.simulate(c, (0.0, 0.0, 0.0), (5.0, 0.0, 0.0), OBSTACLES, time_limit=20.0)
    assert ep["outcome"] == "success" and ep["success"]
    path = ep["path"]
    assert path.dtype == np.float64 and path.ndim == 2 and path.shape[1] == 3
    assert path.shape[0] == ep["ticks"] + 1 or path.shape[0] == ep["ticks"]
    assert np.hypot(path[-1, 0] - 5.0, path[-1, 1]) < 0.4
    assert ep["control_median_ms"] > 0


def test_python_loop_reaches_goal(car, bank):
    c = cuniform.Controller("cu_mppi", vehicle=car, bank=bank, samples=300, cu_samples=300, seed=5)
    c.set_obstacles(OBSTACLES, origin=(-2.0, -4.0), size=(10.0, 8.0), robot_radius=0.25, inflation_radius=0.6)
    goal = np.array([5.0, 0.0, 0.0])
    c.set_goal(goal)
    state = np.zeros(3)
    for _ in range(150):
        u = c.command(state)
        assert c.status == "optimal"
        state = c.plant_step(state, u, c.control_period)
        assert min(np.hypot(state[0] - o[0], state[1] - o[1]) - o[2] for o in OBSTACLES) > 0.0
        if np.hypot(*(state[:2] - goal[:2])) < 0.4:
            break
    assert np.hypot(*(state[:2] - goal[:2])) < 0.4


def test_new_vehicle_prepare_then_cu_mppi_reaches_goal(tmp_path):
    # A vehicle the project ships no file for: longer wheelbase, faster, narrower steering.
    v = cuniform.Vehicle(
        "bicycle", wheelbase=0.45, speed=1.5, min=-24.0, max=24.0, count=9,
        dt=0.2, horizon=2.0, cell_x=0.15, cell_y=0.15, heading_bins=36,
    )
    report = cuniform.prepare(v, tmp_path / "prep", sampler="flow", bank_size=2000, seed=1)
    assert report["bank_size"] == 2000 and report["sampler"] == "flow"
    bank = cuniform.Bank.load(report["bank"])
    assert len(bank) == 2000 and bank.steps == 10
    c = cuniform.Controller("cu_mppi", vehicle=v, bank=bank, samples=300, cu_samples=300)
    ep = cuniform.simulate(c, (0.0, 0.0, 0.0), (6.0, 1.0, 0.0), [[3.0, 0.5, 0.4]], time_limit=20.0)
    assert ep["outcome"] == "success"
