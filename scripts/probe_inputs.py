#!/usr/bin/env python3
"""Bad-input probe (issue 38): runs each case of the issue's list against target/release/darl
on the pure-Rust point mass, and classifies what a user sees.

  CLEAR   refused (exit != 0) with a short message that names the argument/file and the reason
  OK      a valid request that must succeed (exit 0) and did what it says
  SILENT  exit 0 where the input is wrong (a wrong result without a word)
  VAGUE   refused, but with a traceback / a multi-line dump / without the expected words
  LEAK    refused, but left files behind that were not there before

Usage: .venv/bin/python scripts/probe_inputs.py [--out results/probe/inputs.md]
Every case is independent and runs in a scratch directory under /tmp.
"""
import json
import os
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target/release/darl")
TASK = "darl/PointMass-v0"
W = tempfile.mkdtemp(prefix="darl-probe-")


def darl(*args, cwd=None):
    env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/tmp")}
    p = subprocess.run([BIN, *args], cwd=cwd or W, env=env, capture_output=True, text=True)
    return p.returncode, p.stdout, p.stderr


def cfg(algo, name=None, extra=""):
    critic = {
        "td3bc": "critic: {n_critics: 2, n_quantiles: 1, hidden: [16, 16]}\n",
        "bc": "",
    }.get(algo, "critic: {n_critics: 3, n_quantiles: 5, hidden: [16, 16]}\n")
    trunc = "truncation: {eta: 10.0, c_min: 1, c_max: 8}\nuncertainty: {k: 3, reference_samples: 300}\n" if algo == "darl" else ""
    y = (f"algo: {algo}\ntask: {TASK}\nseed: 0\n"
         "train: {steps: 60, batch_size: 32, eval_every: 30, eval_episodes: 2, log_every: 10, checkpoint_every: 30}\n"
         f"actor: {{hidden: [16, 16]}}\n{critic}{trunc}{extra}")
    p = os.path.join(W, f"{name or algo}.yaml")
    open(p, "w").write(y)
    return p


def listing(d):
    out = set()
    for r, ds, fs in os.walk(d):
        for f in fs + ds:
            out.add(os.path.join(r, f))
    return out


RESULTS = []


def case(name, args, expect, words=(), check=None, watch=None):
    """expect: 'refuse' or 'ok'. words: each must appear in stderr (refuse) / stdout+stderr (ok)."""
    before = listing(watch) if watch else None
    code, out, err = darl(*args)
    text = err if expect == "refuse" else out + err
    first = (err.strip().splitlines() or [""])[-1][:160]
    missing = [w for w in words if w not in text]
    if expect == "refuse":
        lines = [l for l in err.strip().splitlines() if not l.startswith("darl: warning")]
        if code == 0:
            v = "SILENT"
        elif "Traceback" in err or "panicked" in err or len(lines) > 3 or missing:
            v = "VAGUE"
        elif watch and listing(watch) - before:
            v = "LEAK"
        else:
            v = "CLEAR"
    else:
        ok = code == 0 and not missing and (check is None or check(out, err))
        v = "OK" if ok else ("SILENT" if code == 0 else "VAGUE")
    RESULTS.append((name, " ".join(["darl", *[a.replace(W, "$W") for a in args]]), code, first.replace(W, "$W"), v, missing))
    return code, out, err


def main():
    out_md = None
    if "--out" in sys.argv:
        out_md = sys.argv[sys.argv.index("--out") + 1]
    ds = os.path.join(W, "pm.hdf5")
    c, o, e = darl("collect", "--task", TASK, "--level", "random", "--size", "2000", "--seed", "1", "--out", ds)
    assert c == 0, e
    dcfg, bcfg = cfg("darl"), cfg("bc")
    runs = os.path.join(W, "runs")
    run0 = os.path.join(runs, "darl-s0")
    c, o, e = darl("train", "--config", dcfg, "--dataset", ds, "--out", run0)
    assert c == 0, e
    brun = os.path.join(W, "bc-run")
    c, o, e = darl("train", "--config", bcfg, "--dataset", ds, "--out", brun)
    assert c == 0, e
    step = sorted(os.listdir(os.path.join(run0, "checkpoints")))[-1]
    ck = os.path.join(run0, "checkpoints", step)

    # --- one seed counts once (table / plot / --member) ---
    shutil.copytree(run0, os.path.join(runs, "darl-s0-copy"))
    case("table on a copied run dir", ["table", runs], "refuse", ["seed 0", "darl-s0-copy"])
    case("plot on a copied run dir", ["plot", runs, "--out", os.path.join(W, "plots")], "refuse", ["seed 0"])
    shutil.rmtree(os.path.join(runs, "darl-s0-copy"))
    rerun = os.path.join(W, "rerun", "darl-s0")
    darl("train", "--config", dcfg, "--dataset", ds, "--out", rerun)
    case("table over two runs of one config and seed", ["table", runs, os.path.dirname(rerun)], "refuse", ["seed 0", "times"])
    case("--dedupe keeps the newer", ["table", runs, os.path.dirname(rerun), "--dedupe"], "ok", ["--dedupe"])
    case("--config C --member C=DIR2 (seed 0 twice)",
         ["train", "--config", dcfg, "--dataset", ds, "--out", os.path.join(W, "m1"), "--member", f"{dcfg}={os.path.join(W, 'm2')}"],
         "refuse", ["same seed"], watch=W)
    case("--seeds 0-1 --member C=X (seed 0 again)",
         ["train", "--config", dcfg, "--dataset", ds, "--seeds", "0-1", "--out", os.path.join(W, "m3"), "--member", f"{dcfg}={os.path.join(W, 'm4')}"],
         "refuse", ["same seed"], watch=W)
    case("--seeds 0,0", ["train", "--config", dcfg, "--seeds", "0,0"], "refuse", ["distinct"])
    case("--member C= (empty run dir)", ["train", "--member", f"{dcfg}="], "refuse", ["RUN_DIR"])
    case("--member =DIR (empty config)", ["train", "--member", f"={os.path.join(W, 'x')}"], "refuse", ["CONFIG"])

    # --- every --checkpoint form verifies the seal ---
    flipped = os.path.join(W, "flipped")
    shutil.copytree(run0, flipped)
    fck = os.path.join(flipped, "checkpoints", step)
    b = bytearray(open(os.path.join(fck, "model.pt"), "rb").read())
    b[len(b) // 2] ^= 0x55
    open(os.path.join(fck, "model.pt"), "wb").write(bytes(b))
    case("eval --checkpoint RUN/checkpoints/step-N, bit-flipped", ["eval", "--checkpoint", fck, "--episodes", "1"], "refuse", ["model.pt"])
    case("rollout --checkpoint step-N, bit-flipped", ["rollout", "--checkpoint", fck, "--episodes", "1"], "refuse", ["model.pt"])
    case("calibrate --checkpoint step-N, bit-flipped", ["calibrate", "--checkpoint", fck, "--samples", "50"], "refuse", ["model.pt"])
    # A run dir falls back to its newest valid checkpoint, saying which one it skipped.
    case("eval --checkpoint RUN (run dir), newest bit-flipped", ["eval", "--checkpoint", flipped, "--episodes", "1"], "ok",
         ["skipping checkpoint", "SHA-256"])
    case("eval --checkpoint step-N, intact", ["eval", "--checkpoint", ck, "--episodes", "1"], "ok", ["return"])
    # (+inf weights under a valid seal: integration test a_step_directory_is_verified_and_non_finite_weights_are_refused)

    # --- --force / --continue hints ---
    edited = os.path.join(W, "edited")
    shutil.copytree(run0, edited)
    y = open(os.path.join(edited, "config.yaml")).read().replace("steps: 60", "steps: 90")
    open(os.path.join(edited, "config.yaml"), "w").write(y)
    case("--resume RUN after a hand edit", ["train", "--resume", edited], "refuse", ["--force"])
    case("--resume RUN --force after a hand edit", ["train", "--resume", edited, "--force"], "ok", ["90 steps"])
    seeded = os.path.join(W, "seeded")
    darl("train", "--config", dcfg, "--dataset", ds, "--seeds", "0-1", "--out", seeded)
    case("--seeds over existing runs", ["train", "--config", dcfg, "--dataset", ds, "--seeds", "0-1", "--out", seeded], "refuse",
         ["--continue"])

    # --- calibrate on a run without adaptive truncation ---
    # Refused, or said plainly (the issue allows either): darl says it in a note.
    case("calibrate on a bc run", ["calibrate", "--checkpoint", brun, "--samples", "50"], "ok", ["no adaptive truncation"])

    # --- recipe records name their recipe file ---
    rec = os.path.join(W, "my-recipe.yaml")
    open(rec, "w").write("sets:\n  - {name: hopper-random-gen-v2, task: hopper, level: random, size: 2000}\n")
    recs = os.path.join(W, "records")
    case("collect --recipe FILE names FILE in datasets.md",
         ["collect", "--recipe", rec, "--records-dir", recs, "--data-dir", os.path.join(W, "data")], "ok", [],
         check=lambda o, e: "my-recipe.yaml" in open(os.path.join(recs, "datasets.md")).read())
    # A tampered record: the set found on disk differs from it.
    j = json.load(open(os.path.join(recs, "datasets.json")))
    for r in (j if isinstance(j, list) else j.get("sets", j.values() if isinstance(j, dict) else [])):
        if isinstance(r, dict) and "episodes" in r:
            r["episodes"] += 1
            r["content_sha256"] = "0" * 64
    json.dump(j, open(os.path.join(recs, "datasets.json"), "w"))
    case("collect finds a set that differs from its record",
         ["collect", "--recipe", rec, "--records-dir", recs, "--data-dir", os.path.join(W, "data")], "ok", ["warning"])

    # --- vague errors ---
    case("--set truncation.eta=abc", ["train", "--config", dcfg, "--set", "truncation.eta=abc"], "refuse", ["--set truncation.eta=abc"])
    case("eval --checkpoint RUN --episodes 0", ["eval", "--checkpoint", run0, "--episodes", "0"], "refuse", ["--episodes"])
    case("rollout --episodes 0", ["rollout", "--checkpoint", run0, "--episodes", "0"], "refuse", ["--episodes"])
    case("eval --policy random --episodes 0", ["eval", "--policy", "random", "--task", TASK, "--episodes", "0"], "refuse", ["--episodes"])
    cut = os.path.join(W, "cut")
    shutil.copytree(run0, cut)
    m = open(os.path.join(cut, "metrics.csv")).read().rstrip("\n")
    open(os.path.join(cut, "metrics.csv"), "w").write(m[: len(m) - 12])
    # The torn last row is left out with a warning naming the file, the line and the reason.
    case("plot --drops on a cut-off metrics row", ["plot", cut, "--drops", "--out", os.path.join(W, "dp")], "ok",
         ["metrics.csv", "cut-off last row"])
    os.makedirs(os.path.join(W, "adir"), exist_ok=True)
    case("collect --out DIR (a directory)",
         ["collect", "--task", TASK, "--level", "random", "--size", "100", "--out", os.path.join(W, "adir")], "refuse", ["adir"])

    # --- rows over different data ---
    ds2 = os.path.join(W, "pm2.hdf5")
    darl("collect", "--task", TASK, "--level", "random", "--size", "2000", "--seed", "2", "--out", ds2)
    other = os.path.join(W, "rows", "bc-s0")
    darl("train", "--config", bcfg, "--dataset", ds2, "--out", other)
    case("table row whose columns trained on different data", ["table", run0, other], "refuse", ["--mixed"])
    case("the same with --mixed (marked)", ["table", run0, other, "--mixed"], "ok", ["--mixed"])

    # --- issue 61: seed grids, sweeps, ignored settings, recipes, calibrate ---
    for arg in ["0-18446744073709551615", "0-99999999", "0-9999"]:
        case(f"--seeds {arg}", ["train", "--config", dcfg, "--dataset", ds, "--seeds", arg, "--out", os.path.join(W, "many")],
             "refuse", ["more than 64 seeds"], watch=W)
    def sweep_file(name, body):
        p = os.path.join(W, f"{name}.yaml")
        open(p, "w").write(body)
        return p
    grp = f"groups:\n  - {{algos: [darl], tasks: [{TASK}], seeds: [0]}}\n"
    case("sweep name ../../escape", ["sweep", "status", sweep_file("esc", "name: ../../escape\n" + grp)], "refuse",
         ["one plain path component"], watch=W)
    for axis, g in [("algos", f"{{algos: [], tasks: [{TASK}]}}"), ("tasks", "{algos: [darl], tasks: []}"),
                    ("seeds", f"{{algos: [darl], tasks: [{TASK}], seeds: []}}")]:
        case(f"sweep group with {axis}: []", ["sweep", "status", sweep_file(f"empty-{axis}", f"name: e\ngroups:\n  - {g}\n")],
             "refuse", [f"groups[0].{axis}: empty"], watch=W)
    case("sweep seeds: [0, 0]", ["sweep", "status", sweep_file("dup", f"name: d\ngroups:\n  - {{algos: [darl], tasks: [{TASK}], seeds: [0, 0]}}\n")],
         "refuse", ["seed 0 is listed twice"], watch=W)
    ncfg = cfg("n-darl")
    for algo, c in [("n-darl", ncfg), ("bc", bcfg)]:
        case(f"--set truncation.rule=linear-distance for {algo}",
             ["train", "--config", c, "--dataset", ds, "--set", "truncation.rule=linear-distance", "--out", os.path.join(W, f"lin-{algo}")],
             "refuse", [f"{algo} does not read truncation.rule"], watch=W)
    case("calibrate --distances on a bc run", ["calibrate", "--checkpoint", brun, "--samples", "50", "--distances"], "ok",
         ["no adaptive truncation"])
    case("calibrate --set with a bad value", ["calibrate", "--checkpoint", run0, "--set", "uncertainty.k=lots"], "refuse",
         ["--set uncertainty.k=lots"])
    case("collect --recipe FILE --force", ["collect", "--recipe", rec, "--force"], "refuse", ["--force"])
    # (TensorBoard on resume, a resume from +inf weights and `context --campaign` on an empty
    # directory: integration tests a_resume_touches_only_darls_own_tensorboard_files,
    # a_step_directory_is_verified_and_non_finite_weights_are_refused, context_lines_come_from_the_committed_files.)

    # --- precision ---
    # bf16 is emulated where the CPU has neither AMX-BF16 nor AVX-512-BF16 (darl then refuses it).
    flags = open("/proc/cpuinfo").read()
    if "amx_bf16" not in flags and "avx512_bf16" not in flags:
        case("bf16 on a CPU that emulates it",
             ["train", "--config", dcfg, "--dataset", ds, "--out", os.path.join(W, "bf"), "--set", "train.precision=bf16"],
             "refuse", ["--allow-slow-bf16"], watch=W)

    counts = {}
    for r in RESULTS:
        counts[r[4]] = counts.get(r[4], 0) + 1
    lines = ["# Bad-input probe (issue 38)", "",
             f"`{os.path.relpath(sys.argv[0], ROOT)}` against `target/release/darl` on the point mass; $W is a scratch dir.", "",
             "counts: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())), "",
             "| case | command | exit | last stderr line | verdict |", "|---|---|---|---|---|"]
    for name, cmd, code, first, v, missing in RESULTS:
        note = f" (missing: {', '.join(missing)})" if missing else ""
        lines.append(f"| {name} | `{cmd}` | {code} | {first.replace('|', '/')} | {v}{note} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if out_md:
        os.makedirs(os.path.dirname(out_md), exist_ok=True)
        open(out_md, "w").write(text)
    shutil.rmtree(W, ignore_errors=True)


if __name__ == "__main__":
    main()
