"""Side by side on the `cuniform bench` scene: cuniform (Rust bench loop, and from Python),
pytorch_mppi and a plain NumPy MPPI, one thread each, interleaved in one run.

Scene (from `cuniform.Costmap.bench_scene()`): 12 m x 12 m costmap at 0.05 m with eight
circles, goal 9 m ahead. Model: the paper's kinematic bicycle (speed 1 m/s, wheelbase
0.324 m, steering +-30 deg), dt 0.2 s, T = 15, steering noise std 0.1 rad, lambda 0.5. Cost:
the paper's J (100 x costmap cost + weighted goal norm per stage, collision cost 1000 on every
stage after a collision, terminal 20 x the smallest goal norm). Closed loop: the robot is
stepped 0.1 s with each command and restarts at the goal or on a collision; only the
controller's step is timed, CPU time with time.process_time().

    python python/benchmarks/peers.py [--rounds 8] [--steps-per-round 25] [--json out.json]

pytorch_mppi and torch are optional (installed only for this benchmark); without them the
table has the cuniform and NumPy rows only.
"""

import argparse
import json
import os
import statistics
import sys
import time

# One thread for every library, set before any of them starts a pool.
for var in ("RAYON_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[var] = "1"

import numpy as np  # noqa: E402

import cuniform  # noqa: E402

K, T, DT, PERIOD = 5000, 15, 0.2, 0.1
SPEED, WHEELBASE, MAX_STEER = 1.0, 0.324, np.radians(30.0)
SIGMA, LAMBDA = 0.1, 0.5
W_OBS, C_COLL, W_TERM, GW_XY, GW_H = 100.0, 1000.0, 20.0, 1.5, 1.0

COSTMAP, START, GOAL = cuniform.Costmap.bench_scene()
COSTS = COSTMAP.costs().astype(np.float64)
OX, OY = COSTMAP.origin
RES = COSTMAP.resolution
H, W = COSTS.shape


def lookup(x, y):
    """Costmap cost at world points (outside the map: lethal, as the bench scene's map)."""
    i = np.floor((x - OX) / RES).astype(np.int64)
    j = np.floor((y - OY) / RES).astype(np.int64)
    inside = (i >= 0) & (i < W) & (j >= 0) & (j < H)
    out = np.ones_like(x)
    out[inside] = COSTS[j[inside], i[inside]]
    return out


def bicycle(s, delta, dt):
    x, y, th = s[..., 0], s[..., 1], s[..., 2]
    return np.stack(
        [x + SPEED * np.cos(th) * dt, y + SPEED * np.sin(th) * dt, th + SPEED * np.tan(delta) / WHEELBASE * dt],
        axis=-1,
    )


class NumpyMppi:
    """A plain vectorised MPPI: Gaussian steering noise, J as above, softmax update, shift."""

    def __init__(self, seed=0):
        self.u = np.zeros(T)
        self.rng = np.random.default_rng(seed)

    def reset(self):
        self.u[:] = 0.0

    def command(self, state):
        eps = self.rng.normal(0.0, SIGMA, size=(K, T))
        eps[0] = 0.0
        v = np.clip(self.u + eps, -MAX_STEER, MAX_STEER)
        x = np.full(K, state[0])
        y = np.full(K, state[1])
        th = np.full(K, state[2])
        cost = np.zeros(K)
        collided = np.zeros(K, dtype=bool)
        frozen = np.zeros(K)
        best = np.full(K, np.inf)
        for t in range(T):
            x, y, th = (x + SPEED * np.cos(th) * DT, y + SPEED * np.sin(th) * DT,
                        th + SPEED * np.tan(v[:, t]) / WHEELBASE * DT)
            g = np.sqrt(GW_XY * ((x - GOAL[0]) ** 2 + (y - GOAL[1]) ** 2)
                        + GW_H * ((np.cos(th) - 1.0) ** 2 + np.sin(th) ** 2))
            obs = lookup(x, y)
            g = np.where(collided, frozen, g)
            stage = np.where(collided, W_OBS * C_COLL, W_OBS * obs) + g
            cost += stage
            best = np.minimum(best, g)
            hit = ~collided & (obs >= 1.0)
            frozen = np.where(hit, g, frozen)
            collided |= hit
        cost += W_TERM * best
        w = np.exp(-(cost - cost.min()) / LAMBDA)
        w /= w.sum()
        self.u = np.clip(self.u + w @ (v - self.u), -MAX_STEER, MAX_STEER)
        u0 = self.u[0]
        # Warm start: shift by one control period (half a planning step) as in cuniform.
        self.u = np.concatenate([self.u[1:], self.u[-1:]]) * 0.5 + self.u * 0.5
        return np.array([u0])


def torch_mppi():
    try:
        import torch
        from pytorch_mppi import MPPI
    except ImportError as e:
        print(f"pytorch_mppi not available ({e}); its row is left out", file=sys.stderr)
        return None
    torch.set_num_threads(1)
    costs = torch.tensor(COSTS, dtype=torch.float64)
    goal = torch.tensor(GOAL, dtype=torch.float64)

    def dynamics(s, a):
        return torch.stack(
            [s[:, 0] + SPEED * torch.cos(s[:, 2]) * DT, s[:, 1] + SPEED * torch.sin(s[:, 2]) * DT,
             s[:, 2] + SPEED * torch.tan(a[:, 0]) / WHEELBASE * DT], dim=1)

    def running_cost(s, a):
        i = torch.floor((s[:, 0] - OX) / RES).long()
        j = torch.floor((s[:, 1] - OY) / RES).long()
        inside = (i >= 0) & (i < W) & (j >= 0) & (j < H)
        obs = torch.ones_like(s[:, 0])
        obs[inside] = costs[j[inside], i[inside]]
        g = torch.sqrt(GW_XY * ((s[:, 0] - goal[0]) ** 2 + (s[:, 1] - goal[1]) ** 2)
                       + GW_H * ((torch.cos(s[:, 2]) - 1.0) ** 2 + torch.sin(s[:, 2]) ** 2))
        return W_OBS * torch.where(obs >= 1.0, torch.full_like(obs, C_COLL), obs) + g

    ctl = MPPI(dynamics, running_cost, 3, torch.tensor([[SIGMA ** 2]], dtype=torch.float64),
               num_samples=K, horizon=T, lambda_=LAMBDA, device="cpu",
               u_min=torch.tensor([-MAX_STEER], dtype=torch.float64),
               u_max=torch.tensor([MAX_STEER], dtype=torch.float64))

    class Wrap:
        def reset(self):
            ctl.reset()

        def command(self, state):
            return ctl.command(torch.tensor(state, dtype=torch.float64)).numpy().reshape(1)

    return Wrap()


class CuniformPy:
    """A cuniform controller called from Python, on the bench's bank and scene."""

    def __init__(self, kind, samples, cu_samples, bank):
        self.c = cuniform.Controller(kind, bank=bank, samples=samples, cu_samples=cu_samples, steps=T, seed=0)
        self.c.set_map(COSTMAP)
        self.c.set_goal(GOAL)

    def reset(self):
        self.c.reset()

    def command(self, state):
        return self.c.command(state)


def closed_loop(ctl, state, steps, wall, cpu, warmup=0):
    """Run `warmup` untimed and `steps` timed steps from `state` (restarting at the goal or a
    collision), as the Rust bench loop does within each of its calls."""
    for k in range(warmup + steps):
        w0, c0 = time.perf_counter(), time.process_time()
        u = ctl.command(state)
        if k >= warmup:
            cpu.append(time.process_time() - c0)
            wall.append(time.perf_counter() - w0)
        state = bicycle(state, u[0], PERIOD)
        if np.hypot(state[0] - GOAL[0], state[1] - GOAL[1]) < 0.4 or COSTMAP.cost_at(state[0], state[1]) >= 1.0:
            state = START.copy()
            ctl.reset()
    return state


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--steps-per-round", type=int, default=25)
    ap.add_argument("--warmup", type=int, default=5, help="untimed steps at the start of each round")
    ap.add_argument("--json", help="also write the figures to this file")
    a = ap.parse_args()
    bank = cuniform.Bank.uniform(cuniform.Vehicle.builtin("ks-coarse"), 5000, steps=T, seed=0)
    methods = {
        "cuniform CU-MPPI from Python (2500 + 2500 x 15)": CuniformPy("cu_mppi", 2500, 2500, bank),
        "cuniform MPPI from Python (5000 x 15)": CuniformPy("mppi", K, 0, None),
        "NumPy MPPI (5000 x 15)": NumpyMppi(),
    }
    pt = torch_mppi()
    if pt is not None:
        methods["pytorch_mppi (5000 x 15)"] = pt
    rust = {"Rust bench loop CU-MPPI (2500 + 2500 x 15)": ("cu_mppi", 2500),
            "Rust bench loop MPPI (5000 x 15)": ("mppi", K)}
    wall = {m: [] for m in list(rust) + list(methods)}
    cpu = {m: [] for m in wall}
    states = {m: START.copy() for m in methods}
    for ctl in methods.values():  # warm-up: first-tick allocations, torch's lazy init
        closed_loop(ctl, START.copy(), 5, [], [])
        ctl.reset()
    for r in range(a.rounds):
        order = list(wall) if r % 2 == 0 else list(reversed(list(wall)))
        for m in order:
            if m in rust:
                kind, k = rust[m]
                rep = cuniform.bench(kind, samples=k, cu_samples=2500, steps=T, iters=a.steps_per_round,
                                     warmup=a.warmup)
                # The bench reports one median per call: the row's median is over the calls.
                # Its CPU time comes from /proc ticks (10 ms) over the call: a mean over calls.
                wall[m].append(rep["median_ms"] / 1e3)
                cpu[m].append(rep["cpu_mean_ms"] / 1e3 if rep["cpu_mean_ms"] is not None else float("nan"))
            else:
                states[m] = closed_loop(methods[m], states[m], a.steps_per_round, wall[m], cpu[m], a.warmup)
    load = os.getloadavg()
    ref = "pytorch_mppi (5000 x 15)" if pt is not None else "NumPy MPPI (5000 x 15)"
    rows = []
    for m in wall:
        rows.append({"method": m, "median_ms": 1e3 * statistics.median(wall[m]),
                     "cpu_ms": 1e3 * statistics.fmean(cpu[m])})
    cpu_ref = next(x["cpu_ms"] for x in rows if x["method"] == ref)
    cpu_np = next(x["cpu_ms"] for x in rows if x["method"] == "NumPy MPPI (5000 x 15)")
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end; {a.rounds} rounds x "
          f"({a.warmup} untimed + {a.steps_per_round} timed) steps per method, interleaved; "
          f"one thread each; Python {sys.version.split()[0]}, {os.cpu_count()} cores")
    print()
    refname = "pytorch_mppi" if pt is not None else "NumPy"
    print(f"| method | median step (ms) | mean CPU per step (ms) | CPU / {refname} | CPU / NumPy |")
    print("|---|---|---|---|---|")
    for x in rows:
        print(f"| {x['method']} | {x['median_ms']:.2f} | {x['cpu_ms']:.2f} | "
              f"{x['cpu_ms'] / cpu_ref:.3f} | {x['cpu_ms'] / cpu_np:.3f} |")
    py_cu = next(x for x in rows if x["method"].startswith("cuniform CU-MPPI"))
    rs_cu = next(x for x in rows if x["method"].startswith("Rust bench loop CU-MPPI"))
    ratio = py_cu["median_ms"] / rs_cu["median_ms"]
    print()
    print(f"CU-MPPI step from Python / Rust bench loop (medians, same run): {ratio:.3f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"load": load, "rows": rows, "python_over_rust_cu_mppi": ratio}, f, indent=1)


if __name__ == "__main__":
    main()
