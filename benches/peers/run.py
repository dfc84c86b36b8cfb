#!/usr/bin/env python3
"""cuniform's MPPI step against a plain NumPy MPPI and pytorch_mppi, side by side.

One command (from the repository root, after `cargo build --release`):

    python3 benches/peers/run.py [--rounds 6] [--iters 40] [--rust-iters 400] [--json out.json]

Dependencies: numpy, torch (CPU) and pytorch_mppi. Install them into a virtual environment:

    python3 -m venv /tmp/peers-venv
    /tmp/peers-venv/bin/pip install numpy pytorch_mppi \
        torch --index-url https://download.pytorch.org/whl/cpu
    /tmp/peers-venv/bin/python benches/peers/run.py

(`--index-url` gives the CPU-only torch wheel; pytorch_mppi then comes from PyPI with
`--extra-index-url https://pypi.org/simple` if the first command cannot find it.) Without
torch / pytorch_mppi the table has the cuniform and NumPy rows only.

What is compared. The scene is the one `cuniform bench` times, written by the binary itself
(`cuniform bench --write-scene`): its 240 x 240 costmap at 0.05 m, start, goal, the paper's
kinematic bicycle (speed, wheelbase, steering limit), dt, control period, steering noise std,
lambda and the paper's J (obstacle weight x cell cost + goal weight x weighted goal norm per
stage, collision cost on every stage after the first collision with the goal cost frozen, stop
at the goal, terminal weight x the smallest goal norm). Every method runs K = 5000 samples x
T = 15 steps, one MPPI iteration, sample 0 noise-free, the clipped-perturbation update and a
warm start, in closed loop: the plant (the same bicycle) is stepped one control period with
each command and restarts at the start on reaching the goal or colliding. NumPy and torch run
in float32, as cuniform does.

How it is timed. Rounds are interleaved (cuniform default, cuniform fast path, NumPy,
pytorch_mppi, then the reverse order next round) so that the machine's load affects every
method alike. Each method runs with one thread (RAYON_NUM_THREADS, OMP_NUM_THREADS,
MKL_NUM_THREADS, OPENBLAS_NUM_THREADS = 1, torch.set_num_threads(1)). The figure is CPU time
per control step (Python: time.process_time around each step; cuniform: the bench's process
CPU time over its timed steps, `cpu_mean_ms`), divided by K x T for ns per sample-step; wall
medians are printed too. Ratios are cuniform's CPU time over each peer's, from the same run.
"""

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

for _v in ("RAYON_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_v] = "1"

import numpy as np  # noqa: E402

K, T = 5000, 15
F = np.float32


def find_binary(arg):
    if arg:
        return arg
    for d in (os.environ.get("CARGO_TARGET_DIR"), "target"):
        if d and os.path.exists(os.path.join(d, "release", "cuniform")):
            return os.path.join(d, "release", "cuniform")
    sys.exit("no cuniform binary: run `cargo build --release` or pass --cuniform PATH")


def find_key(obj, key):
    """The first dict under obj (depth first) holding `key`."""
    if isinstance(obj, dict):
        if key in obj:
            return obj
        obj = list(obj.values())
    if isinstance(obj, list):
        for v in obj:
            r = find_key(v, key)
            if r is not None:
                return r
    return None


class Scene:
    def __init__(self, js):
        cm = js["costmap"]
        self.ox, self.oy = cm["origin"]
        self.res = cm["resolution"]
        self.w, self.h = cm["width"], cm["height"]
        self.outside = cm["outside_cost"]
        self.cells = np.asarray(cm["cells"], dtype=F)
        self.start = np.asarray(js["start"], dtype=np.float64)
        self.goal = np.asarray(js["goal"], dtype=np.float64)
        self.dt = js["dt"]
        self.period = js["control_period"]
        veh = find_key(js["vehicle"], "wheelbase")
        self.speed, self.wheelbase, self.max_steer = veh["speed"], veh["wheelbase"], veh["max_steer"]
        m = js["mppi"]
        self.sigma = m["sigma"] ** 0.5 if m.get("sigma_is_variance") else m["sigma"]
        self.lam = m["lambda"]
        c = find_key(js["cost"], "obstacle_weight")
        self.w_obs, self.c_coll = c["obstacle_weight"], c["collision_cost"]
        self.w_goal, self.w_term = c["goal_weight"], c["terminal_weight"]
        gw = c["goal_weights"]
        self.gw = (gw["x"], gw["y"], gw["heading"])
        self.tol2 = c["goal_tolerance"] ** 2
        if c.get("heading_tolerance_deg", -1.0) >= 0.0:
            sys.exit("heading tolerance not modelled here")

    def lookup(self, x, y, xp=np):
        """Cell cost at (x, y) (the outside cost off the map), as Costmap::cost_at."""
        ix = xp.floor((x - self.ox) / self.res)
        iy = xp.floor((y - self.oy) / self.res)
        inside = (ix >= 0) & (ix < self.w) & (iy >= 0) & (iy < self.h)
        if xp is np:
            idx = np.where(inside, iy * self.w + ix, 0).astype(np.int64)
            return np.where(inside, self.cells[idx], F(self.outside))
        import torch
        idx = torch.where(inside, iy * self.w + ix, torch.zeros_like(ix)).long()
        return torch.where(inside, self.cells_t[idx], torch.full_like(x, self.outside))

    def plant(self, s, delta):
        d = float(np.clip(delta, -self.max_steer, self.max_steer))
        return np.array([s[0] + self.speed * self.period * np.cos(s[2]),
                         s[1] + self.speed * self.period * np.sin(s[2]),
                         s[2] + self.speed * self.period / self.wheelbase * np.tan(d)])

    def done(self, s):
        near = np.hypot(s[0] - self.goal[0], s[1] - self.goal[1]) < 0.4
        return near or self.lookup(np.array([s[0]], F), np.array([s[1]], F))[0] >= 1.0


def shift(u, steps):
    """Warm start by a fractional number of steps (linear interpolation, last value held)."""
    n = len(u)
    t = np.arange(n) + steps
    return np.interp(np.minimum(t, n - 1), np.arange(n), u).astype(u.dtype)


class NumpyMppi:
    """A plain vectorised MPPI with the paper's J (float32)."""

    def __init__(self, sc, seed=0):
        self.sc = sc
        self.rng = np.random.default_rng(seed)
        self.u = np.zeros(T, F)

    def reset(self):
        self.u[:] = 0

    def command(self, state):
        sc = self.sc
        eps = self.rng.standard_normal((K, T), dtype=F) * F(sc.sigma)
        eps[0] = 0
        v = np.clip(self.u + eps, -sc.max_steer, sc.max_steer).astype(F)
        x = np.full(K, state[0], F)
        y = np.full(K, state[1], F)
        th = np.full(K, state[2], F)
        gx, gy = F(sc.goal[0]), F(sc.goal[1])
        gc, gs = F(np.cos(sc.goal[2])), F(np.sin(sc.goal[2]))
        wx, wy, wh = sc.gw
        vdt, kk = F(sc.speed * sc.dt), F(sc.speed * sc.dt / sc.wheelbase)
        j = np.zeros(K, F)
        mg = np.full(K, np.inf, F)
        cost = np.zeros(K, F)
        active = np.ones(K, bool)
        coll_any = np.zeros(K, bool)
        tan_v = np.tan(v)
        for t in range(T):
            x = x + vdt * np.cos(th)
            y = y + vdt * np.sin(th)
            th = th + kk * tan_v[:, t]
            c, s = np.cos(th), np.sin(th)
            dx, dy = x - gx, y - gy
            g = np.sqrt(wx * dx * dx + wy * dy * dy + wh * ((c - gc) ** 2 + (s - gs) ** 2))
            reached = dx * dx + dy * dy <= sc.tol2
            obs = sc.lookup(x, y)
            jn = j + sc.w_obs * obs + sc.w_goal * g
            mgn = np.minimum(mg, g)
            coll = ~reached & (obs >= 1.0)
            jf = np.where(coll, jn + (T - t - 1) * (sc.w_obs * sc.c_coll + sc.w_goal * g), jn)
            fin = active & (reached | coll)
            cost = np.where(fin, jf + sc.w_term * mgn, cost)
            j = np.where(active, jf, j)
            mg = np.where(active, mgn, mg)
            coll_any |= active & coll
            active &= ~(reached | coll)
        cost = np.where(active, j + sc.w_term * np.where(np.isfinite(mg), mg, 0), cost)
        w = np.exp(-(cost - cost.min()) / F(sc.lam))
        w /= w.sum()
        self.u = np.clip(self.u + w @ (v - self.u), -sc.max_steer, sc.max_steer).astype(F)
        u0 = float(self.u[0])
        self.u = shift(self.u, sc.period / sc.dt)
        return u0


def torch_mppi(sc):
    try:
        import torch
        from pytorch_mppi import MPPI
    except ImportError as e:
        print(f"pytorch_mppi not available ({e}); its row is left out", file=sys.stderr)
        return None
    torch.set_num_threads(1)
    dt = torch.float32
    sc.cells_t = torch.tensor(sc.cells, dtype=dt)
    g = torch.tensor([sc.goal[0], sc.goal[1], np.cos(sc.goal[2]), np.sin(sc.goal[2])], dtype=dt)
    wx, wy, wh = sc.gw
    vdt, kk = sc.speed * sc.dt, sc.speed * sc.dt / sc.wheelbase

    # State: x, y, th, stage cost of the last step, smallest goal cost, active, collided,
    # frozen goal cost. J's stop / freeze rules become per-step state, so that pytorch_mppi's
    # running cost (called after each dynamics step) adds exactly J's stage terms.
    def dynamics(s, a):
        x = s[:, 0] + vdt * torch.cos(s[:, 2])
        y = s[:, 1] + vdt * torch.sin(s[:, 2])
        th = s[:, 2] + kk * torch.tan(a[:, 0])
        c, sn = torch.cos(th), torch.sin(th)
        dx, dy = x - g[0], y - g[1]
        gc = torch.sqrt(wx * dx * dx + wy * dy * dy + wh * ((c - g[2]) ** 2 + (sn - g[3]) ** 2))
        reached = dx * dx + dy * dy <= sc.tol2
        obs = sc.lookup(x, y, xp=torch)
        active = s[:, 5] > 0.5
        collided = s[:, 6] > 0.5
        coll = ~reached & (obs >= 1.0)
        live = sc.w_obs * obs + sc.w_goal * gc
        dead = torch.where(collided, sc.w_obs * sc.c_coll + sc.w_goal * s[:, 7], torch.zeros_like(x))
        stage = torch.where(active, live, dead)
        mg = torch.where(active, torch.minimum(s[:, 4], gc), s[:, 4])
        new_coll = collided | (active & coll)
        frozen = torch.where(active & coll, gc, s[:, 7])
        act = active & ~(reached | coll)
        return torch.stack([x, y, th, stage, mg, act.to(dt), new_coll.to(dt), frozen], dim=1)

    def running_cost(s, a):
        return s[:, 3]

    def terminal(states, actions):
        mg = states[..., -1, 4]
        return sc.w_term * torch.where(torch.isfinite(mg), mg, torch.zeros_like(mg)).reshape(-1)

    ctl = MPPI(dynamics, running_cost, 8, torch.tensor([[sc.sigma ** 2]], dtype=dt),
               num_samples=K, horizon=T, lambda_=sc.lam, device="cpu",
               terminal_state_cost=terminal,
               u_min=torch.tensor([-sc.max_steer], dtype=dt),
               u_max=torch.tensor([sc.max_steer], dtype=dt))

    class Wrap:
        def reset(self):
            ctl.reset()

        def command(self, state):
            s = torch.tensor([state[0], state[1], state[2], 0.0, float("inf"), 1.0, 0.0, 0.0], dtype=dt)
            return float(ctl.command(s).reshape(-1)[0])

    return Wrap()


def closed_loop(sc, ctl, state, steps, warmup, cpu, wall):
    for k in range(warmup + steps):
        c0, w0 = time.process_time(), time.perf_counter()
        u = ctl.command(state)
        if k >= warmup:
            cpu.append(time.process_time() - c0)
            wall.append(time.perf_counter() - w0)
        state = sc.plant(state, u)
        if sc.done(state):
            state = sc.start.copy()
            ctl.reset()
    return state


def cuniform_round(binary, extra, iters, warmup):
    cmd = [binary, "bench", "--controller", "mppi", "--samples", str(K), "--steps", str(T),
           "--iters", str(iters), "--json"] + extra
    out = subprocess.run(cmd, check=True, capture_output=True, text=True,
                         env=dict(os.environ, RAYON_NUM_THREADS="1")).stdout
    return json.loads(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cuniform", help="path of the cuniform binary (default target/release)")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--iters", type=int, default=40, help="timed steps per method and round")
    ap.add_argument("--rust-iters", type=int, default=400,
                    help="timed steps per cuniform round (its CPU time comes from 10 ms /proc ticks "
                         "over the whole call, so it needs many steps)")
    ap.add_argument("--warmup", type=int, default=5, help="untimed steps per round")
    ap.add_argument("--json", help="also write the figures to this file")
    a = ap.parse_args()
    binary = find_binary(a.cuniform)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "scene.json")
        subprocess.run([binary, "bench", "--steps", str(T), "--write-scene", path], check=True)
        with open(path) as f:
            sc = Scene(json.load(f))
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip() or "unknown"
    rust = {
        "cuniform MPPI, default (xoshiro noise)": [],
        "cuniform MPPI, fast path (--fast-noise: Philox, AVX2 kernels)": ["--fast-noise"],
        "cuniform MPPI, fast path (--noise-rng ars: ARS, AVX2 kernels)": ["--noise-rng", "ars"],
    }
    py = {"NumPy MPPI": NumpyMppi(sc)}
    pt = torch_mppi(sc)
    if pt is not None:
        py["pytorch_mppi"] = pt
    names = list(rust) + list(py)
    cpu = {m: [] for m in names}
    wall = {m: [] for m in names}
    simd = {}
    states = {m: sc.start.copy() for m in py}
    for ctl in py.values():  # first-call allocations, torch's lazy init
        closed_loop(sc, ctl, sc.start.copy(), 3, 0, [], [])
        ctl.reset()
    for r in range(a.rounds):
        for m in (names if r % 2 == 0 else names[::-1]):
            if m in rust:
                rep = cuniform_round(binary, rust[m], a.rust_iters, a.warmup)
                cpu[m].append(rep["cpu_mean_ms"] / 1e3)
                wall[m].append(rep["median_ms"] / 1e3)
                simd[m] = f'{rep["simd"]}{" fused" if rep["fused"] else ""}, {rep["noise_rng"]}'
            else:
                c, w = [], []
                states[m] = closed_loop(sc, py[m], states[m], a.iters, a.warmup, c, w)
                cpu[m].append(statistics.fmean(c))
                wall[m].append(statistics.median(w))
    load = os.getloadavg()
    rows = []
    for m in names:
        c = statistics.median(cpu[m])
        rows.append({"method": m, "cpu_ms": 1e3 * c, "wall_median_ms": 1e3 * statistics.median(wall[m]),
                     "ns_per_sample_step": c * 1e9 / (K * T), "rounds_cpu_ms": [1e3 * v for v in cpu[m]]})
    by = {x["method"]: x for x in rows}
    cpu_model = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            cpu_model = next(l.split(":", 1)[1].strip() for l in f if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    print(f"commit {commit}; {cpu_model}, {os.cpu_count()} cores; load average {load[0]:.2f} "
          f"{load[1]:.2f} {load[2]:.2f} at the end; {a.rounds} interleaved rounds x ({a.warmup} "
          f"untimed + {a.iters} timed) steps per Python method, {a.rust_iters} per cuniform round; one thread each; K = {K}, T = {T}; "
          f"Python {platform.python_version()}, NumPy {np.__version__}"
          + (f", torch {__import__('torch').__version__}" if pt is not None else ""))
    print()
    peers = [p for p in ("NumPy MPPI", "pytorch_mppi") if p in by]
    head = "| method | CPU per step (ms, median of rounds) | ns per sample-step (CPU) | wall median (ms) |"
    head += "".join(f" CPU / {p} |" for p in peers)
    print(head)
    print("|---|---|---|---|" + "---|" * len(peers))
    for x in rows:
        line = (f"| {x['method']}{' (' + simd[x['method']] + ')' if x['method'] in simd else ''} | "
                f"{x['cpu_ms']:.3f} | {x['ns_per_sample_step']:.2f} | {x['wall_median_ms']:.3f} |")
        line += "".join(f" {x['cpu_ms'] / by[p]['cpu_ms']:.3f} |" for p in peers)
        print(line)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"commit": commit, "cpu": cpu_model, "load": load, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
