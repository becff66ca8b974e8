"""A soak: one `trail-launch` on pixel `jaco/lift` with 2 actors for `--minutes`, sampled every `--interval` s.

Per process of the run (the launcher and every process under it, named by processes.json where it can be):
RSS, its private part (RssAnon: what a leak grows; the replay's shared pages are RssShmem and grow as the
replay fills, by design), open fds and threads; for the run: its ``/dev/shm`` segments and the disk its
directory takes. The ratios are each figure's median over the last `--window` minutes over its median over
the first `--window` minutes after the warm-up (the baseline, measured in the same run). Goals (issue 21):
private RSS growth < 10% after the warm-up, fds, threads and segments flat.

    python benchmarks/soak.py --minutes 60 [--warmup 5] [--interval 30] [--window 5] [--json FILE] [--plot PNG]
    python benchmarks/soak.py --summarize FILE [--warmup 5] [--window 5] [--plot PNG]   # again, from a --json

The run is the default configuration (the paper's networks) with fewer recorded demonstrations (20 + 5),
checkpoints and evaluations every 100 learner steps (`_DEFAULT_SETS`) and ``launch.max_wall_seconds`` = the
soak's length; --set adds overrides.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

SHM = Path("/dev/shm")
# Fewer recorded demonstrations, so the time is spent running; checkpoints (with the replay) and evaluations
# every 100 learner steps, so the hour goes through them several times at the paper networks' ~0.2 updates/s.
_DEFAULT_SETS = ("replay.demo_episodes=20", "replay.holdout_episodes=5", "launch.checkpoint_period=100",
                 "eval.period=100")  # fmt: skip


def _status(pid: int) -> dict[str, int]:
    """VmRSS, RssAnon, RssShmem (kB) and Threads of a process, from /proc/<pid>/status."""
    fields = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "RssAnon", "RssShmem", "Threads"):
            fields[key] = int(value.split()[0])
    return fields


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            found += [int(child) for child in (task / "children").read_text().split()]
        except OSError:
            continue
    return found


def _tree(root: int) -> list[int]:
    pids, todo = [], [root]
    while todo:
        pid = todo.pop()
        pids.append(pid)
        try:
            todo += _children(pid)
        except OSError:
            continue
    return pids


def _name(pid: int, roles: dict[int, str], root: int) -> str:
    if pid == root:
        return "launcher"
    if pid in roles:
        return roles[pid]
    try:
        command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return f"pid-{pid}"
    return "resource_tracker" if "resource_tracker" in command else f"other-{pid}"


def _disk_bytes(path: Path) -> int:
    total = 0
    for directory, _, files in os.walk(path):
        for file in files:
            try:
                total += os.lstat(os.path.join(directory, file)).st_blocks * 512
            except OSError:
                continue
    return total


def sample(root: int, run: Path, shm_before: set[str]) -> dict[str, Any]:
    """One sample of every process under `root` and of the run's shared memory and disk."""
    try:
        roles = {pid: name for name, pid in json.loads((run / "processes.json").read_text()).items()}
    except (OSError, ValueError):
        roles = {}
    processes = {}
    for pid in _tree(root):
        try:
            status = _status(pid)
            fds = len(os.listdir(f"/proc/{pid}/fd"))
        except OSError:
            continue  # ended between the listing and the read
        if "VmRSS" not in status:
            continue  # a zombie: ended, not yet reaped
        processes[_name(pid, roles, root)] = {
            "pid": pid, "rss_kb": status["VmRSS"], "private_kb": status["RssAnon"], "shmem_kb": status["RssShmem"],
            "fds": fds, "threads": status["Threads"],
        }  # fmt: skip
    segments = sorted(set(os.listdir(SHM)) - shm_before)
    return {
        "time": time.time(),
        "processes": processes,
        "shm_segments": len(segments),
        "shm_bytes": sum((SHM / name).stat().st_blocks * 512 for name in segments if (SHM / name).exists()),
        "disk_bytes": _disk_bytes(run),
    }


def summarize(samples: list[dict[str, Any]], warmup_end: float, run_end: float, window: float) -> dict[str, Any]:
    """Per role and per run figure: the baseline (the median over the first `window` seconds after the warm-up),
    the end (the median over the last `window` seconds), min, max and end / baseline. Medians, because the
    learner's allocator swings its private RSS by a third from one sample to the next; a leak moves the median.
    Samples from `run_end` on (the roles stopping at the budget's end) are left out."""
    after = [s for s in samples if warmup_end <= s["time"] < run_end]
    if len(after) < 2:
        raise SystemExit("soak: fewer than 2 samples after the warm-up: expected a longer --minutes")
    window = min(window, (after[-1]["time"] - after[0]["time"]) / 3)
    first = [s for s in after if s["time"] <= after[0]["time"] + window]
    last = [s for s in after if s["time"] >= after[-1]["time"] - window]

    def figure(values: list[float], base: list[float], end: list[float]) -> dict[str, float]:
        baseline, final = statistics.median(base), statistics.median(end)
        return {"baseline": baseline, "end": final, "max": max(values), "min": min(values),
                "ratio": final / baseline if baseline else float("nan")}  # fmt: skip

    def values(group: list[dict[str, Any]], name: str, key: str) -> list[float]:
        return [s["processes"][name][key] for s in group if name in s["processes"]]

    roles: dict[str, Any] = {}
    for name in sorted({n for s in after for n in s["processes"] if not n.startswith("other-")}):
        if not values(first, name, "pid") or not values(last, name, "pid"):
            continue  # not there for the whole soak
        roles[name] = {key: figure(values(after, name, key), values(first, name, key), values(last, name, key))
                       for key in ("rss_kb", "private_kb", "fds", "threads")}  # fmt: skip
        roles[name]["restarted"] = len(set(values(after, name, "pid"))) > 1
    run = {key: figure([s[key] for s in after], [s[key] for s in first], [s[key] for s in last])
           for key in ("shm_segments", "disk_bytes")}  # fmt: skip
    goals = {
        "private_rss_growth_below_10pct": all(r["private_kb"]["ratio"] < 1.10 for r in roles.values()),
        "fds_flat": all(r["fds"]["max"] == r["fds"]["min"] for r in roles.values()),
        "threads_flat": all(r["threads"]["max"] == r["threads"]["min"] for r in roles.values()),
        "shm_segments_flat": run["shm_segments"]["max"] == run["shm_segments"]["min"],
    }
    return {"roles": roles, "run": run, "goals": goals, "window_seconds": window, "samples_used": len(after)}


def report(summary: dict[str, Any]) -> None:
    """The summary as a table, the goals last."""
    print(f"{'process':<18}{'private MiB (base -> end, ratio)':>36}{'RSS MiB':>18}{'fds':>12}{'threads':>12}")
    for name, role in sorted(summary["roles"].items()):
        private, rss = role["private_kb"], role["rss_kb"]
        print(f"{name:<18}{private['baseline'] / 1024:>14.0f} -> {private['end'] / 1024:<6.0f} ({private['ratio']:.3f})"
              f"{rss['baseline'] / 1024:>9.0f} -> {rss['end'] / 1024:<5.0f}"
              f"{role['fds']['min']:>6}-{role['fds']['max']:<5}{role['threads']['min']:>6}-{role['threads']['max']:<5}"
              + (" (restarted)" if role["restarted"] else ""))  # fmt: skip
    shm, disk = summary["run"]["shm_segments"], summary["run"]["disk_bytes"]
    print(f"/dev/shm segments {shm['min']}-{shm['max']}; run dir {disk['baseline'] / 2**30:.2f} -> "
          f"{disk['end'] / 2**30:.2f} GiB (max {disk['max'] / 2**30:.2f}); medians over "
          f"{summary['window_seconds'] / 60:.1f}-minute windows, {summary['samples_used']} samples")  # fmt: skip
    print("goals: " + ", ".join(f"{k} {'met' if v else 'NOT met'}" for k, v in summary["goals"].items()))


def plot(samples: list[dict[str, Any]], warmup_end: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    start = samples[0]["time"]
    minutes = [(s["time"] - start) / 60 for s in samples]
    names = sorted({n for s in samples for n in s["processes"] if not n.startswith("other-")})
    figure, axes = plt.subplots(1, 4, figsize=(18, 4.2))
    for name in names:
        points = [(m, s["processes"][name]) for m, s in zip(minutes, samples, strict=True) if name in s["processes"]]
        xs = [m for m, _ in points]
        axes[0].plot(xs, [p["private_kb"] / 1024 for _, p in points], label=name)
        axes[1].plot(xs, [p["fds"] for _, p in points], label=name)
        axes[2].plot(xs, [p["threads"] for _, p in points], label=name)
    axes[3].plot(minutes, [s["shm_segments"] for s in samples], label="/dev/shm segments")
    if any(s.get("disk_bytes") for s in samples):
        axes[3].plot(minutes, [s["disk_bytes"] / 2**30 for s in samples], label="run dir, GiB")
    titles = ("private RSS (MiB)", "open fds", "threads", "run: shm segments, disk GiB")
    for axis, title in zip(axes, titles, strict=True):
        axis.axvline((warmup_end - start) / 60, color="grey", linestyle=":")
        axis.set_title(title)
        axis.set_xlabel("minutes")
    axes[0].legend(fontsize=7)
    axes[3].legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=80)


def _summarize_saved(path: Path, args: argparse.Namespace) -> int:
    saved = json.loads(path.read_text())
    samples, before = saved["samples"], saved["summary"]
    started, minutes = samples[0]["time"], before["minutes"]
    summary = summarize(samples, started + args.warmup * 60, started + minutes * 60 - min(args.interval, 30.0),
                        args.window * 60)  # fmt: skip
    kept = ("exit_code", "shm_left_after", "load_before", "load_after", "minutes", "command")
    summary.update({key: before[key] for key in kept})
    report(summary)
    if args.json:
        Path(args.json).write_text(json.dumps({"summary": summary, "samples": samples}, indent=1) + "\n")
    if args.plot:
        plot(samples, started + args.warmup * 60, Path(args.plot))
    return 0 if summary["exit_code"] == 0 and all(summary["goals"].values()) and not summary["shm_left_after"] else 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--warmup", type=float, default=5.0, help="minutes before the baseline (default 5)")
    parser.add_argument("--interval", type=float, default=30.0, help="seconds between samples (default 30)")
    parser.add_argument("--window", type=float, default=5.0, help="minutes each median spans (default 5)")
    parser.add_argument("--summarize", metavar="FILE", help="only summarize, print and plot the samples of a --json")
    parser.add_argument(
        "--run-dir",
        help="where the run (DIR/run) and every sample as it is taken "
        "(DIR/soak-samples.jsonl) go (default: a temporary directory, removed)",
    )
    parser.add_argument("--json", metavar="FILE", help="write the samples and the summary here")
    parser.add_argument("--plot", metavar="PNG", help="write a plot of the series here")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="K=V")
    args = parser.parse_args()
    if args.summarize:
        return _summarize_saved(Path(args.summarize), args)
    if not 0 < args.warmup < args.minutes:
        parser.error(f"--warmup {args.warmup:g}: expected more than 0 and less than --minutes ({args.minutes:g})")
    scratch = None if args.run_dir else tempfile.mkdtemp(prefix="trail-soak-")
    run = Path(args.run_dir or scratch) / "run"
    run.parent.mkdir(parents=True, exist_ok=True)
    budget = [f"launch.max_wall_seconds={args.minutes * 60:g}", "launch.max_learner_steps=100000000"]
    command = [sys.executable, "-m", "trail.cli.launch", "--run-dir", str(run), "--actors", "2"]
    for override in (*budget, *_DEFAULT_SETS, *args.sets):
        command += ["--set", override]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "OMP_WAIT_POLICY": "PASSIVE"}
    shm_before = set(os.listdir(SHM))
    load_before = os.getloadavg()
    log = open(Path(args.run_dir or scratch) / "soak-launch.log", "w")  # noqa: SIM115 - open for the whole run
    launcher = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=env)
    samples: list[dict[str, Any]] = []
    started = None
    try:
        while launcher.poll() is None:
            if started is None and (run / "processes.json").is_file():
                started = time.time()  # the roles are up: the soak's clock starts
            if started is not None:
                samples.append(sample(launcher.pid, run, shm_before))
                with open(run.parent / "soak-samples.jsonl", "a") as kept:  # so that no crash loses the hour
                    kept.write(json.dumps(samples[-1]) + "\n")
                print(f"[soak] {(time.time() - started) / 60:5.1f} min: " + ", ".join(
                    f"{n} {p['private_kb'] // 1024} MiB/{p['fds']} fd/{p['threads']} thr"
                    for n, p in sorted(samples[-1]["processes"].items()) if not n.startswith("other-")
                ) + f", shm {samples[-1]['shm_segments']}", flush=True)  # fmt: skip
            deadline = time.monotonic() + (args.interval if started is not None else 1.0)
            while launcher.poll() is None and time.monotonic() < deadline:
                time.sleep(0.5)
    finally:
        if launcher.poll() is None:
            launcher.terminate()
        code = launcher.wait()
        log.close()
    if started is None:
        raise SystemExit(f"soak: the run never started its roles (exit code {code}; see {log.name})")
    left = sorted(set(os.listdir(SHM)) - shm_before)
    summary = summarize(samples, started + args.warmup * 60, started + args.minutes * 60 - min(args.interval, 30.0),
                        args.window * 60)  # fmt: skip
    summary.update({"exit_code": code, "shm_left_after": left, "load_before": load_before,
                    "load_after": os.getloadavg(), "minutes": args.minutes, "command": command})  # fmt: skip
    print(f"\nexit code {code}; /dev/shm entries left after the run: {len(left)}; load average before "
          f"{load_before[0]:.2f}, after {os.getloadavg()[0]:.2f}")  # fmt: skip
    report(summary)
    if args.json:
        Path(args.json).write_text(json.dumps({"summary": summary, "samples": samples}, indent=1) + "\n")
    if args.plot:
        plot(samples, started + args.warmup * 60, Path(args.plot))
    if scratch is not None:
        shutil.rmtree(scratch, ignore_errors=True)
    return 0 if code == 0 and all(summary["goals"].values()) and not left else 1


if __name__ == "__main__":
    sys.exit(main())
