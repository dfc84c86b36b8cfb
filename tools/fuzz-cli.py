#!/usr/bin/env python3
"""Fuzz the cuniform command line as a hostile user would, and classify every outcome.

    tools/fuzz-cli.py [--cases N] [--jobs J] [--seed S] [--bin PATH] [--keep DIR]

Each case mutates one input and runs one command under a limit of 20 s of CPU time (and 180 s
of wall time, for a process that waits):
  - system configs (hostile numbers in place of values, deleted or duplicated lines, byte
    noise) for `levelsets`;
  - controller configs for a short `run --goal`;
  - level-set, flow, bank and model files (bit flips, hostile integers over fields, truncation;
    binary files are often re-sealed with a valid checksum so their body checks are reached)
    for `flow`, `uniformity`, `sample` and `run`;
  - flags (hostile values for every numeric flag of bench, sample, uniformity, bank, run, flow,
    demo).
Outcomes: exit 0 (`ok`), exit 2 (`refused`), 101 (`panic`), 134 (`abort`), killed at a limit
(`hang`), anything else (`other`). A case is "nonsense" when one of its mutations is a value
no valid input holds: a NaN or an infinity, a magnitude past 1e18, a negative value where the
config had a positive one (a count, a size, a step) or in a count/size flag, or a NaN / 1e308
written over 8 bytes of a binary file whose checksum was then re-sealed (or of a model).
Nonsense cases that exit 0 are `suspicious_ok`, each listed with its mutations (a value can be
legitimately accepted: a NaN over the padding of a model's header, say; look at each). The
failures (panic, abort, hang, other) and the suspicious inputs are copied to --keep. Prints one
JSON summary; exits 1 if any case failed.
"""
import argparse
import concurrent.futures as cf
import json
import os
import random
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LIMIT = 20  # CPU seconds
WALL_LIMIT = 180
HOSTILE = ["nan", "inf", "-inf", "-1", "0", "1e308", "-1e308", "5e-324", "1e38", "1e-9",
           "18446744073709551615", "4294967296", "99999999999", "9223372036854775807", "\"x\"",
           "true", "[]"]
HOSTILE_FLAG = ["nan", "inf", "-1", "0", "1e308", "5e-324", "18446744073709551615", "4294967295",
                "99999999999", "1e12", "-0", "x", ""]
NONSENSE = {"nan", "inf", "-inf", "-1", "1e308", "-1e308", "18446744073709551615", "99999999999"}


def fnv1a(data):
    h = 0xCBF29CE484222325
    for b in data:
        h ^= b
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def reseal(b):
    if len(b) >= 24:
        b[-8:] = struct.pack("<Q", fnv1a(bytes(b[:-8])))


NAN_BITS = 0x7FF8000000000000
BIG_BITS = struct.unpack("<Q", struct.pack("<d", 1e308))[0]


def mutate_bytes(rng, b):
    """Mutate b in place; returns why the result is nonsense (a NaN or 1e308 written over 8
    bytes, which no valid field of these files holds), or None."""
    if not b:
        b.append(rng.randrange(256))
        return None
    k = rng.randrange(6)
    if k == 0:
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif k in (1, 2):
        v = rng.choice([0, 1, 2, 1 << 31, 1 << 32, (1 << 64) - 1, 1 << 62, NAN_BITS, BIG_BITS])
        w = rng.choice([8, 4, 2])
        if len(b) >= w:
            i = rng.randrange(len(b) - w + 1)
            b[i:i + w] = struct.pack("<Q", v)[:w]
            if w == 8 and v in (NAN_BITS, BIG_BITS):
                return "%s written at byte %d" % ("NaN" if v == NAN_BITS else "1e308", i)
    elif k == 3:
        del b[rng.randrange(len(b)):]
    elif k == 4:
        i = rng.randrange(len(b))
        b[i:i] = b[i:i + rng.randint(1, 64)]
    else:
        i = rng.randrange(len(b))
        del b[i:i + rng.randint(1, 64)]
    return None


def toml_nonsense(key, old, new):
    """Why `key = new` (replacing `key = old`) is nonsense, or None: NaN and infinities
    anywhere, magnitudes past 1e18 anywhere, and a negative value where the original was a
    non-negative integer (a count) or a positive number."""
    n = new.strip().lower()
    if key == "seed":
        return None  # any u64 is a valid seed
    if n in ("nan", "inf", "-inf"):
        return "%s = %s" % (key, new)
    try:
        v = float(n)
    except ValueError:
        return None
    if abs(v) > 1e18:
        return "%s = %s" % (key, new)
    o = old.split("#")[0].strip()
    try:
        ov = float(o)
    except ValueError:
        return None
    # An action range may be one-sided (min = -30, max = -1 is a valid set of left turns).
    # ... and a negative goal or heading tolerance is documented as "off".
    if v < 0 and ov > 0 and key not in ("min", "max", "goal_tolerance", "heading_tolerance_deg"):
        return "%s = %s (was %s)" % (key, new, o)
    return None


def mutate_toml(rng, text):
    """One mutation of a TOML text: (text, why it is nonsense or None)."""
    lines = text.split("\n")
    values = [i for i, l in enumerate(lines) if " = " in l and not l.lstrip().startswith("#")]
    k = rng.randrange(10)
    why = None
    if k < 7 and values:
        i = rng.choice(values)
        key, old = lines[i].split(" = ", 1)
        new = rng.choice(HOSTILE)
        lines[i] = key + " = " + new
        why = toml_nonsense(key.strip(), old, new)
        if why:
            why = (why, lines[i])
    elif k == 7:
        del lines[rng.randrange(len(lines))]
    elif k == 8:
        i = rng.randrange(len(lines))
        lines.insert(i, lines[i])
    else:
        b = bytearray(text.encode())
        mutate_bytes(rng, b)
        return b.decode("utf-8", "replace"), None
    return "\n".join(lines), why


def run(binary, args, cwd):
    """Run one case under `prlimit --cpu`: LIMIT seconds of CPU time (all threads), and a
    WALL_LIMIT wall-clock guard for a process that sleeps or waits. CPU time, not wall time, is
    the hang criterion because the machine may be shared: under a load of 10 on 2 cores a
    valid 5 s job takes 30 s of wall time."""
    t = time.time()
    try:
        p = subprocess.run(["prlimit", "--cpu=%d:%d" % (LIMIT, LIMIT + 1), "--", binary] + args,
                           cwd=cwd, capture_output=True, timeout=WALL_LIMIT)
        rc = p.returncode
        err = p.stderr.decode("utf-8", "replace")[-400:]
        if rc in (-signal.SIGXCPU, -signal.SIGKILL):
            rc, err = None, "killed after %d s of CPU time" % LIMIT
    except subprocess.TimeoutExpired:
        rc, err = None, "killed after %d s of wall time" % WALL_LIMIT
    dt = time.time() - t
    if rc is None:
        c = "hang"
    elif rc == 0:
        c = "ok"
    elif rc == 2:
        c = "refused"
    elif rc in (101,):
        c = "panic"
    elif rc in (134, -6):
        c = "abort"
    else:
        c = "other"
    return c, err, dt


class Seeds:
    def __init__(self, binary, d):
        self.d = d
        sh = lambda *a: subprocess.run([binary] + list(a), cwd=d, check=True, capture_output=True)
        # The Dubins disjoint system over 1 s (5 steps) keeps the seed files small (the flow
        # file ~0.3 MB instead of 3 MB at 2 s), so re-sealing a mutated copy (FNV-1a in pure
        # Python) stays cheap.
        text = open(os.path.join(ROOT, "configs", "dubins-disjoint.toml")).read()
        assert "horizon = 2.0" in text
        open(os.path.join(d, "seed-system.toml"), "w").write(
            text.replace("horizon = 2.0", "horizon = 1.0"))
        sh("levelsets", "--config", "seed-system.toml", "--out", "seed.cunls")
        sh("flow", "--levelsets", "seed.cunls", "--out", "seed.cunflow")
        sh("bank", "--sampler", "uniform", "--n", "200", "--horizon", "3", "--out", "seed.cuntraj")
        shutil.copy(os.path.join(ROOT, "models", "neural-ks-coarse.safetensors"),
                    os.path.join(d, "seed.safetensors"))
        self.files = {e: open(os.path.join(d, "seed." + e), "rb").read()
                      for e in ["cunls", "cunflow", "cuntraj", "safetensors"]}
        cfg = os.path.join(ROOT, "configs")
        self.systems = [open(os.path.join(cfg, f)).read() for f in sorted(os.listdir(cfg))
                        if f.endswith(".toml")]
        cc = os.path.join(cfg, "controllers")
        self.controllers = [open(os.path.join(cc, f)).read() for f in sorted(os.listdir(cc))]


FLAG_TEMPLATES = [
    ["bench", "--iters", "3", "--samples", "100", "--cu-samples", "100", "--steps", "10"],
    ["sample", "--n", "50", "--horizon", "1.0", "--seed", "1", "--out", "OUT.csv"],
    ["uniformity", "--n", "200", "--horizon", "1.0", "--config", "dubins"],
    ["bank", "--sampler", "uniform", "--n", "100", "--horizon", "1.0", "--out", "OUT.cuntraj"],
    ["run", "--goal", "1,0,0", "--start", "0,0,0", "--goal-tolerance", "0.3",
     "--heading-tolerance", "20", "--time-limit", "1", "--bank", "uniform", "--out", "OUT.png"],
    ["run", "--scenario", "dynamic/5/0/1.0", "--controller", "mppi", "--out", "OUT.png"],
    ["flow", "--levelsets", "seed.cunls", "--sweeps", "3", "--spread", "balanced",
     "--out", "OUT.cunflow"],
    # The small Dubins system and a uniform bank keep a valid demo within a few seconds.
    ["demo", "--config", "dubins", "--bank", "uniform", "--barn-world", "3", "--n", "100",
     "--out", "OUTDIR"],
]


def mutated_toml(rng, t):
    """1-3 mutations of t: (text, the nonsense ones)."""
    whys = []
    for _ in range(rng.randint(1, 3)):
        t, why = mutate_toml(rng, t)
        if why:
            whys.append(why)
    # A nonsense value counts only if its line survived the later mutations (a deleted line,
    # or byte noise over it, leaves a valid file or a different error).
    lines = set(t.split("\n"))
    return t, [why for why, line in whys if line in lines]


def make_case(seeds, rng, d, i):
    """(kind, args, nonsense) for case i, writing its inputs into d; `nonsense` lists the
    mutations no valid input can hold (empty if none)."""
    kind = rng.choice(["system", "controller", "file", "file", "flag"])
    out = lambda ext: os.path.join(d, "out%d.%s" % (i, ext))
    if kind == "system":
        t, whys = mutated_toml(rng, rng.choice(seeds.systems))
        p = os.path.join(d, "sys%d.toml" % i)
        open(p, "w").write(t)
        return kind, ["levelsets", "--config", p, "--out", out("cunls")], whys
    if kind == "controller":
        t, whys = mutated_toml(rng, rng.choice(seeds.controllers))
        p = os.path.join(d, "ctl%d.toml" % i)
        open(p, "w").write(t)
        return kind, ["run", "--goal", "1,0,0", "--time-limit", "1", "--controller-config", p,
                      "--bank", "uniform", "--out", out("png"), "--json"], whys
    if kind == "file":
        ext = rng.choice(list(seeds.files))
        b = bytearray(seeds.files[ext])
        whys = []
        for _ in range(rng.randint(1, 3)):
            why = mutate_bytes(rng, b)
            if why:
                whys.append(why)
        sealed = ext != "safetensors" and rng.random() < 0.7
        if sealed:
            reseal(b)
        elif ext != "safetensors":
            whys = []  # the checksum catches it: not a content check
        p = os.path.join(d, "in%d.%s" % (i, ext))
        open(p, "wb").write(b)
        cmd = {
            "cunls": [["flow", "--levelsets", p, "--out", out("cunflow")],
                      ["uniformity", "--levelsets", p, "--n", "200"]],
            "cunflow": [["sample", "--sampler", "flow", "--flow", p, "--n", "20",
                         "--out", out("csv")]],
            "cuntraj": [["run", "--goal", "1,0,0", "--time-limit", "1", "--bank", p,
                         "--out", out("png")]],
            "safetensors": [["sample", "--sampler", "neural", "--model", p, "--n", "20",
                             "--out", out("csv")]],
        }[ext]
        return "file:" + ext, rng.choice(cmd), whys
    args = list(rng.choice(FLAG_TEMPLATES))
    nums = [j for j in range(1, len(args)) if args[j - 1].startswith("--")
            and not args[j].startswith("--") and "OUT" not in args[j]]
    j = rng.choice(nums)
    v = rng.choice(HOSTILE_FLAG)
    args[j] = v
    args = [a.replace("OUTDIR", out("d")).replace("OUT.", out("x") + ".") for a in args]
    # Any u64 is a seed; a negative --heading-tolerance is documented as "ignore the heading".
    nonsense = v in NONSENSE and args[j - 1] not in ("--seed",) and not (
        args[j - 1] == "--heading-tolerance" and v == "-1")
    return "flag:" + args[0], args, ["%s %s" % (args[j - 1], v)] if nonsense else []


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bin", default=os.path.join(
        os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target")), "release", "cuniform"))
    ap.add_argument("--keep", default="fuzz-cli-failures")
    a = ap.parse_args()
    work = tempfile.mkdtemp(prefix="fuzz-cli-")
    seeds = Seeds(a.bin, work)
    counts, by_kind, failures, suspicious, t0 = {}, {}, [], [], time.time()
    slowest = []
    nonsense_cases = 0

    def one(i):
        # Each case has its own generator, so case i is the same whatever --jobs and order.
        rng = random.Random("%d/%d" % (a.seed, i))
        kind, args, nonsense = make_case(seeds, rng, work, i)
        c, err, dt = run(a.bin, args, work)
        return i, kind, args, nonsense, c, err, dt

    with cf.ThreadPoolExecutor(a.jobs) as ex:
        for i, kind, args, nonsense, c, err, dt in ex.map(one, range(a.cases)):
            nonsense_cases += bool(nonsense)
            counts[c] = counts.get(c, 0) + 1
            slowest.append((round(dt, 1), c, args[0]))
            by_kind.setdefault(kind, {}).setdefault(c, 0)
            by_kind[kind][c] += 1
            if c not in ("ok", "refused"):
                failures.append({"case": i, "class": c, "args": args, "stderr": err})
            elif c == "ok" and nonsense:
                suspicious.append({"case": i, "kind": kind, "nonsense": nonsense,
                                   "args": args})
    if failures or suspicious:
        os.makedirs(a.keep, exist_ok=True)
        for f in failures + suspicious:
            for x in f["args"]:
                if x.startswith(work) and os.path.isfile(x):
                    shutil.copy(x, a.keep)
    summary = {"cases": a.cases, "seconds": round(time.time() - t0, 1), "outcomes": counts,
               "by_kind": by_kind, "nonsense_cases": nonsense_cases,
               "suspicious_ok": len(suspicious), "suspicious": suspicious,
               "slowest_wall_s": sorted(slowest, reverse=True)[:5],
               "failures": failures[:20]}
    print(json.dumps(summary, indent=1))
    shutil.rmtree(work, ignore_errors=True)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
