#!/usr/bin/env python3
"""Fuzz the cuniform command line as a hostile user would, and classify every outcome.

    tools/fuzz-cli.py [--cases N] [--jobs J] [--seed S] [--bin PATH] [--keep DIR]

Each case mutates one input and runs one command under a 20 s limit:
  - system configs (hostile numbers in place of values, deleted or duplicated lines, byte
    noise) for `levelsets`;
  - controller configs for a short `run --goal`;
  - level-set, flow, bank and model files (bit flips, hostile integers over fields, truncation;
    binary files are often re-sealed with a valid checksum so their body checks are reached)
    for `flow`, `uniformity`, `sample` and `run`;
  - flags (hostile values for every numeric flag of bench, sample, uniformity, bank, run, flow,
    demo).
Outcomes: exit 0 (`ok`), exit 2 (`refused`), 101 (`panic`), 134 (`abort`), killed after 20 s
(`hang`), anything else (`other`). `ok` cases whose mutation was a NaN, an infinity or a
negative count in a flag are also counted as `suspicious_ok`. The failures (panic, abort, hang,
other) are copied to --keep. Prints one JSON summary; exits 1 if any case failed.
"""
import argparse
import concurrent.futures as cf
import json
import os
import random
import shutil
import struct
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LIMIT = 20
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


def mutate_bytes(rng, b):
    if not b:
        b.append(rng.randrange(256))
        return
    k = rng.randrange(6)
    if k == 0:
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif k in (1, 2):
        v = rng.choice([0, 1, 2, 1 << 31, 1 << 32, (1 << 64) - 1, 1 << 62, 0x7FF8000000000000,
                        struct.unpack("<Q", struct.pack("<d", 1e308))[0]])
        w = rng.choice([8, 4, 2])
        if len(b) >= w:
            i = rng.randrange(len(b) - w + 1)
            b[i:i + w] = struct.pack("<Q", v)[:w]
    elif k == 3:
        del b[rng.randrange(len(b)):]
    elif k == 4:
        i = rng.randrange(len(b))
        b[i:i] = b[i:i + rng.randint(1, 64)]
    else:
        i = rng.randrange(len(b))
        del b[i:i + rng.randint(1, 64)]


def mutate_toml(rng, text):
    lines = text.split("\n")
    values = [i for i, l in enumerate(lines) if " = " in l and not l.lstrip().startswith("#")]
    k = rng.randrange(10)
    if k < 7 and values:
        i = rng.choice(values)
        lines[i] = lines[i].split(" = ")[0] + " = " + rng.choice(HOSTILE)
    elif k == 7:
        del lines[rng.randrange(len(lines))]
    elif k == 8:
        i = rng.randrange(len(lines))
        lines.insert(i, lines[i])
    else:
        b = bytearray(text.encode())
        mutate_bytes(rng, b)
        return b.decode("utf-8", "replace")
    return "\n".join(lines)


def run(binary, args, cwd):
    t = time.time()
    try:
        p = subprocess.run([binary] + args, cwd=cwd, capture_output=True, timeout=LIMIT)
        rc = p.returncode
        err = p.stderr.decode("utf-8", "replace")[-400:]
    except subprocess.TimeoutExpired:
        rc, err = None, "killed after %d s" % LIMIT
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
        sh("levelsets", "--config", "dubins-disjoint", "--out", "seed.cunls")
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
    ["demo", "--barn-world", "3", "--n", "100", "--out", "OUTDIR"],
]


def make_case(seeds, rng, d, i):
    """(kind, args, nonsense) for case i, writing its inputs into d."""
    kind = rng.choice(["system", "controller", "file", "file", "flag"])
    out = lambda ext: os.path.join(d, "out%d.%s" % (i, ext))
    if kind == "system":
        t = rng.choice(seeds.systems)
        for _ in range(rng.randint(1, 3)):
            t = mutate_toml(rng, t)
        p = os.path.join(d, "sys%d.toml" % i)
        open(p, "w").write(t)
        return kind, ["levelsets", "--config", p, "--out", out("cunls")], False
    if kind == "controller":
        t = rng.choice(seeds.controllers)
        for _ in range(rng.randint(1, 3)):
            t = mutate_toml(rng, t)
        p = os.path.join(d, "ctl%d.toml" % i)
        open(p, "w").write(t)
        return kind, ["run", "--goal", "1,0,0", "--time-limit", "1", "--controller-config", p,
                      "--bank", "uniform", "--out", out("png"), "--json"], False
    if kind == "file":
        ext = rng.choice(list(seeds.files))
        b = bytearray(seeds.files[ext])
        for _ in range(rng.randint(1, 3)):
            mutate_bytes(rng, b)
        if ext != "safetensors" and rng.random() < 0.7:
            reseal(b)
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
        return "file:" + ext, rng.choice(cmd), False
    args = list(rng.choice(FLAG_TEMPLATES))
    nums = [j for j in range(1, len(args)) if args[j - 1].startswith("--")
            and not args[j].startswith("--") and "OUT" not in args[j]]
    j = rng.choice(nums)
    v = rng.choice(HOSTILE_FLAG)
    args[j] = v
    args = [a.replace("OUTDIR", out("d")).replace("OUT.", out("x") + ".") for a in args]
    return "flag:" + args[0], args, v in NONSENSE and args[j - 1] not in ("--seed",)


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
    rng = random.Random(a.seed)
    cases = [make_case(seeds, rng, work, i) for i in range(a.cases)]
    counts, by_kind, failures, suspicious, t0 = {}, {}, [], [], time.time()

    def one(i):
        kind, args, nonsense = cases[i]
        c, err, dt = run(a.bin, args, work)
        return i, kind, args, nonsense, c, err, dt

    with cf.ThreadPoolExecutor(a.jobs) as ex:
        for i, kind, args, nonsense, c, err, dt in ex.map(one, range(a.cases)):
            counts[c] = counts.get(c, 0) + 1
            by_kind.setdefault(kind, {}).setdefault(c, 0)
            by_kind[kind][c] += 1
            if c not in ("ok", "refused"):
                failures.append({"case": i, "class": c, "args": args, "stderr": err})
            elif c == "ok" and nonsense:
                suspicious.append({"case": i, "args": args})
    if failures:
        os.makedirs(a.keep, exist_ok=True)
        for f in failures:
            for x in f["args"]:
                if x.startswith(work) and os.path.isfile(x):
                    shutil.copy(x, a.keep)
    summary = {"cases": a.cases, "seconds": round(time.time() - t0, 1), "outcomes": counts,
               "by_kind": by_kind, "suspicious_ok": len(suspicious),
               "suspicious_examples": suspicious[:10], "failures": failures[:20]}
    print(json.dumps(summary, indent=1))
    shutil.rmtree(work, ignore_errors=True)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
