"""Every error path is a Python exception carrying the library's message (never a crash)."""

import os
import shutil
import subprocess

import numpy as np
import pytest

import cuniform

BAD_MODEL = '[dynamics]\nmodel = "hovercraft"\n[actions]\nmin = -30.0\nmax = 30.0\ncount = 5\n' \
    '[time]\ndt = 0.2\nhorizon = 3.0\n[grid]\ncell_x = 0.1\ncell_y = 0.1\n'


def cli():
    exe = os.environ.get("CUNIFORM_BIN") or shutil.which("cuniform")
    return exe if exe and os.path.exists(exe) else None


@pytest.mark.parametrize("text", ["[dynamics\n", BAD_MODEL, "[grid]\ncell_x = -1.0\n"])
def test_vehicle_file_errors_match_the_cli(tmp_path, text):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ValueError) as e:
        cuniform.Vehicle.from_toml(f)
    msg = str(e.value)
    assert msg.startswith(("cannot parse config", "invalid config field"))
    exe = cli()
    if exe is None:
        pytest.skip("cuniform binary not built (CUNIFORM_BIN): message compared with Rust only")
    r = subprocess.run([exe, "prepare", "--config", str(f), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    assert r.stderr.strip() == f"error: {msg}".strip()


def test_missing_files(tmp_path):
    with pytest.raises(ValueError, match="nope.toml"):
        cuniform.Vehicle.from_toml(tmp_path / "nope.toml")
    with pytest.raises(ValueError, match="must be a .toml file"):
        cuniform.Vehicle.from_toml(tmp_path / "v.json")
    with pytest.raises(ValueError, match="nope.cuntraj"):
        cuniform.Bank.load(tmp_path / "nope.cuntraj")
    junk = tmp_path / "junk.cuntraj"
    junk.write_bytes(b"\x00" * 64)
    with pytest.raises(ValueError):
        cuniform.Bank.load(junk)
    with pytest.raises(ValueError, match="nope.toml"):
        cuniform.Controller(config=tmp_path / "nope.toml")
    bad = tmp_path / "c.toml"
    bad.write_text("kind = 3\n")
    with pytest.raises(ValueError, match="c.toml"):
        cuniform.Controller(config=bad)
    with pytest.raises(ValueError, match="cost.toml"):
        cuniform.Controller("mppi", cost=tmp_path / "cost.toml")


def test_vehicle_errors():
    with pytest.raises(ValueError, match="no built-in system"):
        cuniform.Vehicle.builtin("nope")
    with pytest.raises(ValueError):
        cuniform.Vehicle("hovercraft")
    with pytest.raises(ValueError):
        cuniform.Vehicle("bicycle", wheelbase=-1.0, speed=1.0)
    with pytest.raises(ValueError):
        cuniform.Vehicle("bicycle", wheelbase=0.3, speed=1.0, dt=0.0)
    with pytest.raises(ValueError):
        cuniform.Vehicle("bicycle", wheelbase=0.3, speed=1.0, count=10**9)
    with pytest.raises(ValueError, match="speeds"):
        cuniform.Vehicle("bicycle", wheelbase=0.3, speeds=[1.0] * 5000)


def test_controller_construction_errors(car, bank):
    with pytest.raises(ValueError, match="nope"):
        cuniform.Controller("nope")
    with pytest.raises(ValueError, match="needs a trajectory bank"):
        cuniform.Controller("cu_mppi", vehicle=car)
    with pytest.raises(ValueError):
        cuniform.Controller("mppi", samples=0)
    with pytest.raises(ValueError):
        cuniform.Controller("mppi", samples=10**9)
    with pytest.raises(ValueError):
        cuniform.Controller("mppi", steps=0)
    other = cuniform.Vehicle("bicycle", wheelbase=0.5, speed=2.0, min=-20, max=20, count=5)
    with pytest.raises(ValueError):
        cuniform.Controller("cu_mppi", vehicle=other, bank=bank)
    with pytest.raises(TypeError):
        cuniform.Controller("mppi", vehicle="ks")


def test_command_errors(car, bank):
    c = cuniform.Controller("cu_mppi", vehicle=car, bank=bank, samples=100, cu_samples=100)
    with pytest.raises(ValueError, match="no costmap"):
        c.command(np.zeros(3))
    c.set_obstacles([[2.0, 0.0, 0.3]], (-2, -2), (6, 4))
    with pytest.raises(ValueError, match="no goal"):
        c.command(np.zeros(3))
    c.set_goal((3.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="not finite"):
        c.command([np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="must have 3 entries"):
        c.command(np.zeros(4))
    with pytest.raises(TypeError, match="float32"):
        c.command(np.zeros(3, dtype=np.float32))
    with pytest.raises(TypeError, match="2-D"):
        c.command(np.zeros((3, 1)))
    with pytest.raises(TypeError):
        c.command("abc")
    with pytest.raises(TypeError):
        c.command(None)
    with pytest.raises(ValueError, match="goal"):
        c.set_goal((1.0, np.inf, 0.0))
    with pytest.raises(ValueError, match="controls"):
        c.plant_step(np.zeros(3), [0.1, 0.2], 0.1)
    with pytest.raises(ValueError, match="dt"):
        c.plant_step(np.zeros(3), [0.1], -0.1)
    # After all of that the controller still works.
    assert c.command(np.zeros(3)).shape == (1,)


def test_map_errors(ctl):
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        ctl.set_obstacles(np.zeros((2, 2)), (0, 0), (1, 1))
    with pytest.raises(TypeError, match="int64"):
        ctl.set_obstacles(np.zeros((2, 3), dtype=np.int64), (0, 0), (1, 1))
    with pytest.raises(ValueError, match="non-finite"):
        ctl.set_obstacles([[0.0, 0.0, -1.0]], (0, 0), (1, 1))
    with pytest.raises(ValueError, match="resolution"):
        ctl.set_obstacles([[0.0, 0.0, 1.0]], (0, 0), (1, 1), resolution=0.0)
    with pytest.raises(ValueError, match="at most"):
        ctl.set_obstacles([[0.0, 0.0, 1.0]], (0, 0), (1e6, 1e6))
    with pytest.raises(ValueError, match="origin"):
        ctl.set_obstacles([[0.0, 0.0, 1.0]], (0, 0, 0), (1, 1))
    with pytest.raises(TypeError, match="bool or float64"):
        ctl.set_costmap(np.zeros((10, 10), dtype=np.int8), (0, 0), 0.05)
    with pytest.raises(TypeError, match="1-D"):
        ctl.set_costmap(np.zeros(10), (0, 0), 0.05)
    with pytest.raises(ValueError, match="resolution"):
        ctl.set_costmap(np.zeros((10, 10)), (0, 0), -1.0)
    with pytest.raises(ValueError, match="origin"):
        ctl.set_costmap(np.zeros((10, 10)), (np.nan, 0), 0.05)
    with pytest.raises(ValueError, match="no cells"):
        ctl.set_costmap(np.zeros((0, 10)), (0, 0), 0.05)
    with pytest.raises(ValueError, match="inflation"):
        ctl.set_costmap(np.zeros((10, 10)), (0, 0), 0.05, robot_radius=-1.0)
    with pytest.raises(ValueError):
        ctl.set_path(np.zeros((1, 2)))
    with pytest.raises(ValueError, match=r"shape \(n, 2\)"):
        ctl.set_path(np.zeros((3, 3)))
    with pytest.raises(ValueError):
        ctl.set_path([[0.0, 0.0], [1.0, 1.0]], weight=-1.0)
    # The failed calls changed nothing.
    assert ctl.command(np.zeros(3)).shape == (1,)


def test_function_errors(tmp_path, car, ctl):
    with pytest.raises(ValueError, match="sampler"):
        cuniform.prepare(car, tmp_path / "p", sampler="magic")
    with pytest.raises(ValueError, match="bank_size"):
        cuniform.prepare(car, tmp_path / "p", bank_size=0)
    with pytest.raises(ValueError, match="epochs"):
        cuniform.prepare(car, tmp_path / "p", epochs=0)
    with pytest.raises(ValueError, match="bank size"):
        cuniform.Bank.uniform(car, 0)
    with pytest.raises(ValueError, match="nope"):
        cuniform.bench("nope")
    with pytest.raises(ValueError, match="iters"):
        cuniform.bench("mppi", iters=0)
    with pytest.raises(ValueError, match="time_limit"):
        cuniform.simulate(ctl, (0, 0, 0), (1, 0, 0), time_limit=-1.0)
    with pytest.raises(ValueError, match="ticks"):
        cuniform.simulate(ctl, (0, 0, 0), (1, 0, 0), time_limit=1e9)
    with pytest.raises(ValueError):
        cuniform.simulate(ctl, (0, 0, 0), (1, 0, 0), position_noise=-1.0)
    with pytest.raises(ValueError, match="start"):
        cuniform.simulate(ctl, (0, 0), (1, 0, 0))
