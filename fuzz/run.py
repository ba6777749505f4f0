"""The fuzz loop: trials on every target until the time budget runs out, a table of outcomes, the distinct
failures with a command that reproduces each (see docs/fuzzing.md)."""

from __future__ import annotations

import argparse
import os
import random
import shutil
import stat
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from .execute import Trial, Workers, run_subprocess
from .outcome import BAD, GOOD, Run, outcome, problems, shape
from .targets import TARGETS

TIMEOUT = 20.0  # seconds a trial may take before it counts as a hang (a small file; the machine may be loaded)


@dataclass
class Finding:
    target: str
    trial: int
    outcome: str
    message: str
    command: str
    count: int = 1


@dataclass
class Tally:
    counts: Counter = field(default_factory=Counter)  # (target, outcome) -> runs
    findings: dict = field(default_factory=dict)  # (target, outcome, message shape) -> Finding
    lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def tried(self) -> int:
        return sum(self.counts.values())

    @property
    def bad(self) -> int:
        return sum(n for (_, kind), n in self.counts.items() if kind in BAD)


def make_trial(target: str, seed: int, index: int, seeds: dict, work: Path) -> tuple[Trial, list[str]]:
    """Trial ``index`` of ``target`` for ``seed``: the same three numbers always make the same case."""
    rng = random.Random(f"{seed}/{target}/{index}")
    spec = TARGETS[target]
    root = work / f"{target}-{index}"
    if root.exists():
        shutil.rmtree(root)
    root.mkdir(parents=True)
    return spec.make(rng, rng.choice(seeds[spec.seeds]), root, f"{target}-{index}")


def reproduction(target: str, seed: int, index: int) -> str:
    return f"python -m fuzz --target {target} --seed {seed} --trial {index}"


def save_case(trial: Trial, out: Path, line: str, run: Run, kind: str) -> Path:
    """Copy the case folder to ``out`` (FIFOs and links recreated, never opened) with ``REPRODUCE.txt``."""
    folder = out / trial.name
    if folder.exists():
        shutil.rmtree(folder)

    def special(directory, names):
        return [
            n
            for n in names
            if not stat.S_ISREG(os.lstat(os.path.join(directory, n)).st_mode)
            and not stat.S_ISDIR(os.lstat(os.path.join(directory, n)).st_mode)
        ]

    shutil.copytree(trial.root, folder, ignore=special)
    for path in Path(trial.root).rglob("*"):
        mode = os.lstat(path).st_mode
        copy = folder / path.relative_to(trial.root)
        if stat.S_ISFIFO(mode):
            os.mkfifo(copy)
        elif stat.S_ISLNK(mode):
            copy.symlink_to(os.readlink(path))
    (folder / "REPRODUCE.txt").write_text(
        f"{kind}\n{line}\ncd {folder} && {trial.command_line()}\n\nexit {run.code}, {run.seconds:.1f} s\n"
        f"stderr:\n{run.stderr[:4000]}\noutside: {run.outside}\n"
    )
    return folder


def record(tally: Tally, target: str, seed: int, index: int, trial: Trial, run: Run, out: Path | None) -> str:
    kind = outcome(run, trial.root, trial.several_lines_ok)
    with tally.lock:
        tally.counts[target, kind] += 1
        if kind in GOOD:
            return kind
        message = run.stderr if run.stderr.strip() else f"(no stderr; {run.outside[:2] or kind})"
        key = (target, kind, shape(message, trial.root))
        if key in tally.findings:
            tally.findings[key].count += 1
            return kind
        line = reproduction(target, seed, index)
        tally.findings[key] = Finding(target, index, kind, shape(message, trial.root), line)
    if out is not None:
        save_case(trial, out, line, run, kind)
    return kind


def fuzz(
    targets: list[str],
    seed: int,
    seconds: float,
    out: Path | None,
    jobs: int = 2,
    quiet: bool = False,
    trials: int | None = None,
) -> Tally:
    """Run trials round-robin over ``targets`` on ``jobs`` in-process workers for ``seconds``, or, with ``trials``,
    exactly that many per target (the same cases on every machine: what CI runs)."""
    from .seeds import make_seeds

    tally = Tally()
    with tempfile.TemporaryDirectory(prefix="dqtool-fuzz-") as scratch:
        seeds = make_seeds(Path(scratch) / "seeds")
        deadline = time.monotonic() + (seconds if trials is None else 10**9)
        counter = iter(range(10**9))
        counter_lock = threading.Lock()

        def loop(slot: int, workers: Workers):
            while trials is not None or time.monotonic() < deadline:
                with counter_lock:
                    number = next(counter)
                if trials is not None and number >= trials * len(targets):
                    return
                target = targets[number % len(targets)]
                index = number // len(targets)
                trial, _ = make_trial(target, seed, index, seeds, Path(scratch) / f"slot{slot}")
                run = workers.run(slot, trial, TIMEOUT)
                kind = record(tally, target, seed, index, trial, run, out)
                if not quiet and kind in BAD:
                    print(f"{kind:18} {reproduction(target, seed, index)}", file=sys.stderr, flush=True)
                shutil.rmtree(trial.root, ignore_errors=True)

        with Workers(jobs) as workers:
            threads = [threading.Thread(target=loop, args=(slot, workers)) for slot in range(jobs)]
            for thread in threads:
                thread.start()
            for thread in threads:
                thread.join()
    return tally


def table(tally: Tally, targets: list[str]) -> str:
    kinds = [k for k in GOOD + BAD if any(tally.counts[t, k] for t in targets)] or list(GOOD)
    width = max(len(t) for t in targets + ["target"])
    rows = [f"{'target':{width}}  {'tried':>6}  " + "  ".join(f"{k:>{max(len(k), 5)}}" for k in kinds)]
    for target in targets + ["all"]:
        names = targets if target == "all" else [target]
        tried = sum(tally.counts[t, k] for t in names for k in GOOD + BAD)
        cells = [f"{sum(tally.counts[t, k] for t in names):>{max(len(k), 5)}}" for k in kinds]
        rows.append(f"{target:{width}}  {tried:>6}  " + "  ".join(cells))
    return "\n".join(rows)


def replay(target: str, seed: int, index: int, keep: Path | None) -> int:
    """Make one trial again and run it in a subprocess (the reproduction of a finding); prints what happened."""
    from .seeds import make_seeds

    with tempfile.TemporaryDirectory(prefix="dqtool-fuzz-replay-") as scratch:
        seeds = make_seeds(Path(scratch) / "seeds")
        trial, done = make_trial(target, seed, index, seeds, Path(scratch))
        run = run_subprocess(trial, timeout=TIMEOUT)
        found = problems(run, trial.root, trial.several_lines_ok)
        print(f"mutations: {', '.join(done) or 'none'}")
        print(f"command:   {trial.command_line()}")
        print(f"exit {run.code} in {run.seconds:.1f} s, outcome: {', '.join(found) or outcome(run, trial.root)}")
        if run.outside:
            print(f"opened outside the folder: {', '.join(run.outside)}")
        print(run.stderr.rstrip()[:4000])
        if keep is not None:
            print(f"case saved in {save_case(trial, keep, reproduction(target, seed, index), run, 'replay')}")
        return 1 if found else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m fuzz", description=__doc__)
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=float, help="time budget in minutes")
    budget.add_argument("--seconds", type=float, help="time budget in seconds [default: 60]")
    parser.add_argument("--seed", type=int, default=0, help="the seed: same seed, same cases [default: 0]")
    parser.add_argument(
        "--target", action="append", choices=sorted(TARGETS), help="fuzz only this reader (repeatable) [default: all]"
    )
    parser.add_argument("--out", type=Path, help="save each distinct failing case here, with REPRODUCE.txt")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes [default: 2]")
    parser.add_argument("--trials", type=int, help="run exactly this many trials per target (no time budget)")
    parser.add_argument("--trial", type=int, help="replay this one trial (of one --target) in a subprocess")
    args = parser.parse_args(argv)
    targets = args.target or list(TARGETS)
    if args.trial is not None:
        if len(targets) != 1:
            parser.error("--trial needs exactly one --target")
        return replay(targets[0], args.seed, args.trial, args.out)
    seconds = args.minutes * 60 if args.minutes is not None else args.seconds or 60.0
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    tally = fuzz(targets, args.seed, seconds, args.out, args.jobs, trials=args.trials)
    print(table(tally, targets))
    print(
        f"\n{tally.tried} cases in {time.monotonic() - started:.0f} s, seed {args.seed}: "
        f"{tally.bad} bad outcomes, {len(tally.findings)} distinct"
    )
    for finding in sorted(tally.findings.values(), key=lambda f: (f.target, f.outcome, -f.count)):
        print(f"- {finding.target} {finding.outcome} x{finding.count}: {finding.message}\n    {finding.command}")
    return 1 if tally.bad else 0
