"""The GPU validation and performance runs as one resumable command, with named cases read from one file.

    python benchmarks/campaign.py --list                          # every case: estimate, output, what it runs
    python benchmarks/campaign.py --list "cylinder-re40-*"        # the cases a pattern selects
    python benchmarks/campaign.py CASE [CASE ...] --out DIR --device cuda:0 [--budget-s 540]
    python benchmarks/campaign.py "sphere-*" --out DIR --dry-run  # the command lines, nothing run

Cases are read from ``benchmarks/campaign.toml`` (``--cases FILE`` for another): each is a command line, an
estimate of its GPU seconds and the name of its output file. A case's result is **recorded** when
``DIR/<output>`` exists; a recorded case is skipped, so the same command can be called again until every case is
recorded. Work in progress lives in ``DIR/.partial/`` and is moved into place when the case completes:

- a command that writes ``{output}`` itself (``--json {output}``, ``--out {output}``) writes into ``.partial``;
  a file is moved to ``DIR`` when the command ends having written it, a folder when the command's exit status is
  one of the case's ``exit_ok`` (default 0; a study resumes from the folder it finds there);
- a command that only prints has its stdout and stderr as its output (a blow-up report is a result too);
- a case run in legs (``resume`` and ``{checkpoint}``: examples/flow_past_body.py, falling_sphere.py, swimmer.py
  ``--checkpoint``/``--restart``) runs ``command`` first and ``resume`` on each later call (once
  ``.partial/<case>.h5`` exists), until the last JSON line of its output reaches its ``t_requested``.

``--jobs N`` runs up to N cases at once (separate processes on the same device: small runs leave most of a GPU idle;
on one GPU they overlap only with CUDA MPS running, ``nvidia-cuda-mps-control -d``, see docs/performance.md); each
case's wall seconds are then measured beside the others, and its log line says how many ran at once. A case with
``slots = K`` takes K of the N (all N if K > N): a large 3D run then shares the card with fewer small ones, which it
slows many times over (seen on an H200: a 2D cylinder run of 425,664 particles stepped at 13.2 ms per step beside
two 3D sphere runs, 2.45 ms beside 2D runs and one sphere). Cases start in the file's order, each once its slots are
free. ``--budget-s`` bounds the whole call: a case whose estimate does not fit in what is left is not started (nor
any case once less than ``GRACE_S`` is left; a case in legs starts whatever its estimate, since what its leg reaches
is kept), and a running case is stopped when the budget is spent: it gets
SIGTERM, then SIGKILL if it is still running ``GRACE_S`` (45 s) later, so a call may end up to ``GRACE_S`` after its
budget (give ``--budget-s`` that much below any hard limit around the call). The examples run in legs stop at
SIGTERM within 100 steps and write their checkpoint and a summary of the run so far (exit 143): a legged case
stopped so keeps its checkpoint in ``.partial`` and resumes from it on the next call (it is recorded only if its run
had already reached ``t_requested``); any other stopped case is not recorded (a study resumes from its folder,
anything else starts over). Every attempt appends a line to ``DIR/campaign.jsonl`` (case, command, start, wall
seconds, exit status, whether and how the budget stopped it, recorded, card) and its stdout and stderr to
``DIR/logs/<case>.log``. SIGTERM to the campaign itself (an outer time limit) stops its running cases the same way,
starts no other, and ends the call with exit status 143.

Placeholders in commands: ``{device}``, ``{output}``, ``{checkpoint}``, ``{out}`` (DIR). A leading ``python``
runs this interpreter, a leading ``warp-rsph`` the package's CLI. Commands run from the repository root.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CASES = Path(__file__).resolve().parent / "campaign.toml"
_APPEND = threading.Lock()  # concurrent cases append to one campaign.jsonl and print to one stdout
STOP = threading.Event()
"""Set when the campaign itself gets SIGTERM (an outer time limit, a scheduler): its running cases are stopped as
when the budget is spent (SIGTERM, SIGKILL ``GRACE_S`` later), no further case is started, and it exits 143."""
GRACE_S = 45.0
"""Seconds between the SIGTERM that stops a running case when the budget is spent and the SIGKILL that follows if
it is still running: time for a run in legs to reach its next check (up to 100 steps: 23 s at the largest legged
case's estimated 0.23 s a step, falling-sphere-h32) and write its checkpoint. A case is not started with less than
this left of the budget: it would be stopped before it has stepped."""


@dataclass(frozen=True)
class Case:
    name: str
    what: str
    command: str
    gpu_s: float
    output: str
    resume: str | None = None  # a case run in legs: the command of every leg after the first
    legs: int = 1  # the estimated number of legs (gpu_s is one leg's estimate)
    exit_ok: tuple[int, ...] = (0,)  # exit statuses after which an output folder is a result (3: a guarded blow-up)
    slots: int = 1  # how many of --jobs' slots the case takes while it runs

    @property
    def writes_output(self) -> bool:
        return "{output}" in self.command

    def total_s(self) -> float:
        return self.gpu_s * self.legs


class CampaignError(ValueError):
    pass


def load_cases(path: Path = DEFAULT_CASES) -> dict[str, Case]:
    with open(path, "rb") as f:
        data = tomllib.load(f)
    unknown = set(data) - {"cases"}
    if unknown:
        raise CampaignError(f"{path}: only [cases.NAME] tables are allowed, found {sorted(unknown)}")
    cases = {}
    for name, c in data.get("cases", {}).items():
        for key in ("what", "command", "gpu_s", "output"):
            if key not in c:
                raise CampaignError(f"{path}: case {name}: missing {key}")
        extra = set(c) - {"what", "command", "gpu_s", "output", "resume", "legs", "exit_ok", "slots"}
        if extra:
            raise CampaignError(f"{path}: case {name}: unknown keys {sorted(extra)}")
        case = Case(name=name, **{k: tuple(v) if k == "exit_ok" else v for k, v in c.items()})
        if case.resume is not None and ("{checkpoint}" not in case.command or not case.writes_output):
            raise CampaignError(f"{path}: case {name}: a case with resume needs {{checkpoint}} and {{output}}")
        if not isinstance(case.gpu_s, (int, float)) or case.gpu_s <= 0:
            raise CampaignError(f"{path}: case {name}: gpu_s must be a positive number of seconds")
        if not isinstance(case.slots, int) or isinstance(case.slots, bool) or case.slots < 1:
            raise CampaignError(f"{path}: case {name}: slots must be a whole number of at least 1")
        cases[name] = case
    return cases


def select(cases: dict[str, Case], patterns: list[str]) -> list[Case]:
    """The cases the names or shell patterns select, in the file's order; an unmatched pattern is an error."""
    if not patterns:
        return list(cases.values())
    chosen = set()
    for p in patterns:
        hit = [n for n in cases if fnmatch.fnmatchcase(n, p)]
        if not hit:
            raise CampaignError(f"no case matches {p!r} (python benchmarks/campaign.py --list)")
        chosen.update(hit)
    return [c for n, c in cases.items() if n in chosen]


def argv_of(command: str, **values: str) -> list[str]:
    argv = shlex.split(command.format(**values))
    if argv and argv[0] == "python":
        argv[0] = sys.executable
    elif argv and argv[0] == "warp-rsph":
        argv[:1] = [sys.executable, "-m", "warp_rsph.cli"]
    return argv


def _complete(case: Case, partial: Path, rc: int) -> bool:
    """Whether the case's work in .partial is a finished result: a non-empty file (a failed check in it is a
    result too), a folder from a command that ended with one of the case's exit_ok statuses, a legged run's
    whole run."""
    if not partial.exists():
        return False
    if partial.is_dir():
        return rc in case.exit_ok
    if partial.stat().st_size == 0:
        return False
    if case.resume is None:
        return True
    for line in reversed(partial.read_text().splitlines()):  # the last summary (a killed write leaves a cut line)
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        return r["t_end"] >= r["t_requested"] * (1.0 - 1e-9)
    return False


def _card() -> str:
    try:
        out = subprocess.run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"], capture_output=True,
                             text=True, timeout=20)
        return out.stdout.strip().splitlines()[0] if out.returncode == 0 and out.stdout.strip() else "none"
    except (OSError, subprocess.SubprocessError):
        return "none"


def _wait(proc: subprocess.Popen, time_left: float | None, grace_s: float) -> tuple[int, str | None]:
    """Wait for ``proc`` to end; once ``time_left`` seconds have passed or the campaign got SIGTERM (``STOP``), send
    it SIGTERM, then SIGKILL if it still runs ``grace_s`` seconds later. Returns its exit status and how it was
    stopped: None (it ended by itself), "SIGTERM" or "SIGKILL"."""
    deadline = None if time_left is None else time.monotonic() + time_left
    while True:
        wait = 0.5 if deadline is None else max(0.0, min(0.5, deadline - time.monotonic()))
        try:
            return proc.wait(timeout=wait), None
        except subprocess.TimeoutExpired:
            if STOP.is_set() or (deadline is not None and time.monotonic() >= deadline):
                break
    proc.send_signal(signal.SIGTERM)  # a run in legs stops at its next check and writes its checkpoint and summary
    try:
        return proc.wait(timeout=grace_s), "SIGTERM"
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait(), "SIGKILL"


def run_case(case: Case, out: Path, device: str, time_left: float | None, card: str, say=print, *,
             jobs: int = 1, grace_s: float | None = None) -> bool:
    """Run one case (or its next leg); returns whether its result is now recorded. ``time_left``: seconds after
    which the case gets SIGTERM, and SIGKILL ``grace_s`` (default ``GRACE_S``) seconds later if still running (None:
    no limit)."""
    grace_s = GRACE_S if grace_s is None else grace_s
    partial_dir, logs = out / ".partial", out / "logs"
    partial_dir.mkdir(parents=True, exist_ok=True)
    logs.mkdir(exist_ok=True)
    partial = partial_dir / case.output
    checkpoint = partial_dir / f"{case.name}.h5"
    first_leg = not checkpoint.exists()
    command = case.command if case.resume is None or first_leg else case.resume
    if partial.is_file() and case.resume is None:
        partial.unlink()  # what a stopped attempt left: the case starts over (a folder is kept: a study resumes)
    argv = argv_of(command, device=device, output=str(partial), checkpoint=str(checkpoint), out=str(out))
    start = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    with _APPEND:
        say(f"== {case.name}: {shlex.join(argv)}", flush=True)
    t0 = time.perf_counter()
    with open(logs / f"{case.name}.log", "a") as log:
        log.write(f"# {start} {shlex.join(argv)}\n")
        log.flush()
        log_start = log.tell()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, env=env)
        rc, stop = _wait(proc, time_left, grace_s)
    by = None if stop is None else ("the campaign's SIGTERM" if STOP.is_set() else "the budget")
    wall = time.perf_counter() - t0
    if not case.writes_output and stop is None:  # the printed report is the result
        with open(logs / f"{case.name}.log") as log:
            log.seek(log_start)
            partial.write_text(log.read())
    # a stopped case is a result only when it is a legged run whose summary says it had reached its end
    recorded = (stop is None or (stop == "SIGTERM" and case.resume is not None)) and _complete(case, partial, rc)
    if recorded:
        shutil.move(partial, out / case.output)
        checkpoint.unlink(missing_ok=True)
    record = {"case": case.name, "command": shlex.join(argv), "start": start, "wall_s": round(wall, 2), "rc": rc,
              "stopped_by_budget": by == "the budget", "stopped_by_signal": by == "the campaign's SIGTERM",
              "stop_signal": stop, "recorded": recorded, "card": card, "device": device, "jobs": jobs}  # fmt: skip
    tail = (logs / f"{case.name}.log").read_text().splitlines()[-3:]
    stopped = {None: "", "SIGTERM": f", stopped by {by} (SIGTERM)",
               "SIGKILL": f", stopped by {by} (SIGTERM, then SIGKILL {grace_s:g} s later)"}[stop]  # fmt: skip
    if stop is not None and case.resume is not None and checkpoint.exists() and not recorded:
        stopped += f"; resumes from {checkpoint.name}"
    with _APPEND:
        with open(out / "campaign.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")
        say(f"== {case.name} ended:\n" + "\n".join("   " + line for line in tail)
            + f"\n   {'recorded' if recorded else 'not recorded'} ({wall:.1f} s, exit {rc}{stopped})", flush=True)
    return recorded


def run(cases: list[Case], out: Path, device: str, budget_s: float | None, say=print, *,
        jobs: int = 1, grace_s: float | None = None) -> dict[str, str]:
    """Run the cases not yet recorded, in order (up to ``jobs`` at once), within the budget (a running case is
    stopped when it is spent: SIGTERM, then SIGKILL ``grace_s`` seconds later, default ``GRACE_S``); returns each
    case's outcome."""
    grace_s = GRACE_S if grace_s is None else grace_s
    if jobs < 1:
        raise CampaignError(f"--jobs must be at least 1, not {jobs}")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    card = _card()

    slots = _Slots(jobs)

    def one(turn: int, case: Case) -> str:
        if (out / case.output).exists():
            slots.skip(turn)
            with _APPEND:
                say(f"-- {case.name}: recorded in {out / case.output}, skipped")
            return "skipped: recorded"
        need = min(case.slots, jobs)
        slots.acquire(turn, need)
        try:
            if STOP.is_set():
                return "skipped: the campaign was stopped"
            left = None if budget_s is None else budget_s - (time.perf_counter() - t0)
            if left is not None and not _fits(case, left, grace_s):
                with _APPEND:
                    say(f"-- {case.name}: estimated {case.gpu_s:g} s, {left:.0f} s of the budget left"
                        + (f" (less than the {grace_s:g} s grace of a stop)" if left < grace_s else "")
                        + ": not started")
                return "skipped: does not fit"
            recorded = run_case(case, out, device, left, card, say, jobs=jobs, grace_s=grace_s)
            return "recorded" if recorded else "not recorded"
        finally:
            slots.release(need)

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return dict(zip((c.name for c in cases), pool.map(one, range(len(cases)), cases), strict=True))


def _fits(case: Case, left: float, grace_s: float) -> bool:
    """Whether ``case`` is started with ``left`` seconds of the budget: none with less than the grace of a stop (it
    would be stopped before it has stepped); a case in legs whatever its estimate (a stopped leg writes its
    checkpoint within the grace, and the next call resumes from it); any other only when its estimate fits (a
    stopped run of it is lost)."""
    return left >= grace_s and (case.resume is not None or case.gpu_s <= left)


class _Slots:
    """The --jobs slots, handed out in the cases' order: case number ``turn`` waits until every earlier case has
    started (or was skipped) and ``n`` slots are free, so a case that takes many slots is not passed over for ever
    by small ones behind it."""

    def __init__(self, total: int):
        self.free, self.turn, self.cond = total, 0, threading.Condition()

    def acquire(self, turn: int, n: int) -> None:
        with self.cond:
            self.cond.wait_for(lambda: self.turn == turn and self.free >= n)
            self.free -= n
            self.turn += 1
            self.cond.notify_all()

    def skip(self, turn: int) -> None:
        with self.cond:
            self.cond.wait_for(lambda: self.turn == turn)
            self.turn += 1
            self.cond.notify_all()

    def release(self, n: int) -> None:
        with self.cond:
            self.free += n
            self.cond.notify_all()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("cases", nargs="*", help="case names or shell patterns (quote them); --list: all by default")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.add_argument("--cases", dest="cases_file", default=str(DEFAULT_CASES), help="the case file (TOML)")
    p.add_argument("--out", default=None, help="the results folder (one output per case; rerun to resume)")
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--budget-s", type=float, default=None, help="wall seconds for this call (default: no limit)")
    p.add_argument("--jobs", type=int, default=1, help="cases run at once on the device (default 1)")
    p.add_argument("--dry-run", action="store_true", help="print the commands of the selected cases, run nothing")
    args = p.parse_args(argv)
    try:
        cases = load_cases(Path(args.cases_file))
        chosen = select(cases, args.cases)
    except (CampaignError, OSError, tomllib.TOMLDecodeError) as e:
        print(f"campaign: {e}", file=sys.stderr)
        return 2
    if args.list:
        out = Path(args.out) if args.out else None
        print("| case | GPU s (est.) | output | recorded | what |\n|---|---:|---|---|---|")
        for c in chosen:
            est = f"{c.gpu_s:g}" + (f" x {c.legs}" if c.legs > 1 else "")
            rec = "yes" if out is not None and (out / c.output).exists() else ("no" if out is not None else "")
            print(f"| {c.name} | {est} | {c.output} | {rec} | {c.what} |")
        print(f"\n{len(chosen)} cases, about {sum(c.total_s() for c in chosen) / 60:.0f} GPU minutes in all")
        return 0
    if not args.cases:
        p.error("name the cases to run (or patterns, e.g. 'cylinder-*'); --list shows them")
    if args.dry_run:
        out = Path(args.out or "DIR")
        for c in chosen:
            print(f"{c.name}: " + shlex.join(argv_of(c.command, device=args.device, output=str(out / c.output),
                                                     checkpoint=str(out / ".partial" / f"{c.name}.h5"),
                                                     out=str(out))))
        return 0
    if args.out is None:
        p.error("--out DIR is required to run cases")
    STOP.clear()

    def stop(signum, frame):
        if not STOP.is_set():
            print(f"campaign: SIGTERM: stopping the running cases (SIGTERM, SIGKILL {GRACE_S:g} s later if still "
                  f"running), starting no other", file=sys.stderr, flush=True)  # fmt: skip
        STOP.set()

    previous = signal.signal(signal.SIGTERM, stop) if threading.current_thread() is threading.main_thread() else None
    try:
        outcome = run(chosen, Path(args.out), args.device, args.budget_s, jobs=args.jobs)
    except CampaignError as e:
        print(f"campaign: {e}", file=sys.stderr)
        return 2
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    left = [n for n, o in outcome.items() if not o.startswith(("recorded", "skipped: recorded"))]
    print(f"{len(outcome) - len(left)} of {len(outcome)} cases recorded in {args.out}"
          + (f"; not yet: {' '.join(left)}" if left else ""))
    if STOP.is_set():
        return 128 + signal.SIGTERM
    return 0 if not left else 1


if __name__ == "__main__":
    sys.exit(main())
