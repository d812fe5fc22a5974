"""Configs x seeds on Ray: one ``Trainer(cfg).run()`` per Ray task, resumable, with a progress view.

Layout of a sweep directory (``runs/sweeps/<budget>/`` by default)::

    plan.json                      the budget and the planned (experiment, config, seed) rows
    trials/<config>-s<seed>/       one run folder per trial (config.json, metrics.csv, model.zip, ...)
        trial.json                 what the trial is (its TrainConfig, less the folder and threads)
        result.json                the marker of a finished trial, written atomically, last
    results.csv, curves.csv        the tables (reports.tables), rebuilt after every sweep

Resuming: a trial whose ``result.json`` exists is skipped; one with a checkpoint (model.zip +
its SB3 step count) resumes from it (``resume=True``, metrics rows after the checkpoint dropped); one
without is started afresh. A trial whose saved ``trial.json`` differs from the current plan (the
preset was retuned, say) is refused unless ``on_change="rerun"``, which moves the old folder aside.
A new env-step budget alone is not such a change: a trial that stopped at its target within the
new budget is kept, one that ran to a smaller budget continues from its last checkpoint (its old
marker kept as ``result.to-<steps>.json``, its ``trial.json`` noting ``extended_from``; being
resumed, it is not bit-identical to a trial trained to the larger budget in one go), and a budget
below what a trial already ran counts as a change.

Ray: local Ray with ``max_concurrent`` CPUs by default; a cluster when ``address`` or
``RAY_ADDRESS`` names one (the repository is shipped as the job's working_dir; give a sweep
directory on a shared filesystem to resume there, otherwise each finished trial's files are
copied back to this machine).
"""
from __future__ import annotations

import base64
import dataclasses
import datetime as dt
import json
import os
import socket
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from common.atomic import atomic_write
from common.cli import UserError
from common.outputs import remove_named
# what a trial is lives in reports/recipe.py; these names are also reports.sweep's, as before
from reports.recipe import budget_task_digest, identity, trial_config, with_defaults  # noqa: F401
from reports.tables import read_result, read_trial
from training.run_folder import WRITTEN
from reports.experiments import (EXPERIMENT_KEYS, PRESET, Budget, PlanRow, Trial, plan,
                                 unique_trials)

ROOT = Path(__file__).resolve().parents[1]
SWEEP_ROOT = Path("runs/sweeps")
RESULT = "result.json"
TRIAL = "trial.json"
ERROR = "error.txt"
SHIPPED = ("config.json", "metrics.csv", "checkpoint.json", "actor.pt", "model.zip", TRIAL, RESULT)


class SweepError(UserError, RuntimeError):
    """A sweep that cannot go on; the message says why and what to do."""


def default_sweep_dir(budget: Budget) -> Path:
    return SWEEP_ROOT / budget.name


# -- one trial, in a Ray worker (or in-process) ----------------------------------------------
def prepare(cfg) -> tuple[object, bool]:
    """Decide fresh start or resume for the trial's folder; returns (cfg to run, resumed).
    The Trainer drops the metrics rows past the checkpoint when it resumes."""
    from training.checkpoint import checkpoint_state

    d = cfg.run_dir
    if not d.exists():
        return cfg, False
    state = checkpoint_state(d)
    if state is not None and (d / "config.json").is_file():
        if state["steps_to_target"] is not None and cfg.target_success is not None:
            # it had reached the target when it was cut off: evaluate, do not train on
            cfg = dataclasses.replace(cfg, max_env_steps=max(state["env_steps"], 1))
        return dataclasses.replace(cfg, resume=True), True
    # a start that never reached a checkpoint: nothing worth keeping of what it wrote
    remove_named(d, (*WRITTEN, TRIAL, ERROR))
    return cfg, False


def execute_trial(cfg_json: str, trial_json: str, ship_files: bool = False) -> dict:
    """Train one trial to its budget or target and write its marker; returns the result."""
    from training.config import TrainConfig
    from training.run import Trainer

    cfg = TrainConfig.from_json(cfg_json)
    marker = cfg.run_dir / RESULT
    if marker.is_file():
        return {**read_result(marker), "skipped": True}
    cfg, resumed = prepare(cfg)
    cfg.run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write(cfg.run_dir / TRIAL, trial_json)
    t0 = time.time()
    res = Trainer(cfg).run()
    ev = res.final_eval
    result = {
        "trial": cfg.run_name, "status": "done", "env_steps": res.env_steps, "wall_s": res.wall_s,
        "reached_target": res.reached_target, "steps_to_target": res.steps_to_target,
        "wall_to_target": res.wall_to_target, "target_success": cfg.target_success,
        "final": None if ev is None else {"episodes": ev.episodes, "terminated": ev.terminated,
                                          "rates": ev.rates, "mean_return": ev.mean_return},
        "resumed": resumed, "session_s": time.time() - t0, "host": socket.gethostname(),
        "finished_at": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
    }
    atomic_write(marker, json.dumps(result, indent=2))
    if ship_files:
        result["files"] = {n: base64.b64encode((cfg.run_dir / n).read_bytes()).decode()
                           for n in SHIPPED if (cfg.run_dir / n).is_file()}
    return result


# -- the sweep -------------------------------------------------------------------------------
@dataclass
class TrialState:
    trial: Trial
    run_dir: Path
    cfg_json: str
    trial_json: str
    status: str = "todo"  # todo | done | running | error | changed | carried
    result: dict | None = None
    error: str | None = None


@dataclass
class SweepSummary:
    sweep_dir: Path
    rows: list[PlanRow]
    states: dict[str, TrialState]
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    errors: dict[str, str] = field(default_factory=dict)


def trial_states(budget: Budget, rows: list[PlanRow], sweep_dir: Path,
                 carried=None) -> dict[str, TrialState]:
    """Each planned trial's state; with ``carried`` (reports.carry.Carried), a trial with no
    folder whose committed row matches it is 'carried' (not run: the tables take that row)."""
    states = {}
    task = budget_task_digest(budget)
    for t in unique_trials(rows):
        cfg = trial_config(t, budget, sweep_dir)
        tj = json.dumps({"trial": t.name, "budget": budget.name, "config": identity(cfg),
                         "task": task}, indent=2, sort_keys=True)
        st = TrialState(t, cfg.run_dir, cfg.to_json(), tj)
        saved, marker = cfg.run_dir / TRIAL, cfg.run_dir / RESULT
        result = read_result(marker) if marker.is_file() else None
        old = read_trial(saved) if saved.is_file() else None
        if old is not None and old.get("task", task) != task:
            st.status = "changed"  # another task: no budget extends it
        elif old is not None and with_defaults(old["config"]) != identity(cfg):
            st.status = budget_change(with_defaults(old["config"]), identity(cfg), result)
            # the budget it first ran to, kept across later extensions
            first = old.get("extended_from", old["config"]["max_env_steps"])
            if st.status == "extend" or (st.status == "kept" and "extended_from" in old):
                st.trial_json = json.dumps({**json.loads(tj), "extended_from": first},
                                           indent=2, sort_keys=True)
        elif result is not None:
            st.status = "done"
        elif not cfg.run_dir.exists() and carried is not None and carried.row(t) is not None:
            st.status = "carried"
        if st.status in ("done", "kept"):
            st.result = result
        states[t.name] = st
    return states


def run_order(states: dict[str, TrialState]) -> list[TrialState]:
    """The trials to run, seed by seed (plan order within a seed): a sweep stopped part way
    leaves every arm with the same seeds, so the verdicts it can give already compare like
    with like."""
    return sorted((s for s in states.values() if s.status == "todo"), key=lambda s: s.trial.seed)


def budget_change(old: dict, new: dict, result: dict | None) -> str:
    """What a change of the trial's config means when it may be a new env-step budget alone:
    'kept' (it stopped at its target within the new budget: still valid), 'extend' (it ran to a
    smaller budget: continue from its last checkpoint), 'todo' (unfinished: resume to the new
    budget) or 'changed' (anything else, including a budget below what it already ran)."""
    others = lambda d: {k: v for k, v in d.items() if k != "max_env_steps"}
    if others(old) != others(new):
        return "changed"
    cap_old, cap_new = old["max_env_steps"], new["max_env_steps"]
    if result is None:
        return "todo" if cap_new >= cap_old else "changed"
    if result.get("reached_target") and result["env_steps"] <= cap_new:
        return "kept"
    if not result.get("reached_target") and cap_new > cap_old:
        return "extend"
    return "changed"


def _changed_fields(st: TrialState) -> list[str]:
    saved, planned = read_trial(st.run_dir / TRIAL), json.loads(st.trial_json)
    old, new = with_defaults(saved["config"]), planned["config"]
    task = ([f"the task (digest {saved['task']}, now {planned['task']}: the system's constants "
             "or MJCF)"] if saved.get("task", planned["task"]) != planned["task"] else [])
    return task + sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))


def write_plan(sweep_dir: Path, budget: Budget, rows: list[PlanRow]) -> None:
    sweep_dir.mkdir(parents=True, exist_ok=True)
    atomic_write(sweep_dir / "plan.json", json.dumps({
        "budget": dataclasses.asdict(budget) | {"env_steps_per_trial": budget.env_steps()},
        "preset": budget.preset, "system": budget.system,
        "rows": [{"experiment": r.experiment, "config": r.config, "trial": r.trial.name,
                  "label": r.trial.config.label, "seed": r.trial.seed,
                  "values": {k: (list(v) if isinstance(v, tuple) else v)
                             for k, v in r.trial.config.overrides}} for r in rows],
    }, indent=2, default=str))


def connect(address: str | None, max_concurrent: int, num_cpus: int | None = None) -> tuple[bool, bool]:
    """Start or join Ray; returns (we started it, it is a cluster)."""
    import ray

    if ray.is_initialized():
        return False, False
    address = address or os.environ.get("RAY_ADDRESS")
    if address:
        ray.init(address=address, log_to_driver=False, runtime_env={
            "working_dir": str(ROOT), "env_vars": {"PYTHONPATH": "."},
            "excludes": ["runs/", "build/", ".venv/", ".git/", "*.egg-info/", "reports/*/work/"]})
        return True, True
    start_local_ray(num_cpus or max(max_concurrent, 1))
    return True, False


LOCAL_RAY_SYSTEM_CONFIG = {
    # a loaded machine (CI runs on the submitting one) is slow, not broken: Ray's own defaults
    # (60 s to register a worker, 5 s health checks) turned a busy minute into a dead sweep
    "worker_register_timeout_seconds": 600,
    "health_check_period_ms": 10_000,
    "health_check_timeout_ms": 60_000,
    "health_check_failure_threshold": 30,
    "gcs_rpc_server_reconnect_timeout_s": 600,
}


def start_local_ray(num_cpus: int) -> None:
    """Local Ray as small as it goes: ``num_cpus`` worker slots, no dashboard, a 100 MB object
    store (trials return small dicts), generous timeouts."""
    import ray

    ray.init(num_cpus=num_cpus, num_gpus=0, include_dashboard=False, log_to_driver=False,
             configure_logging=False, object_store_memory=100 * 1024 * 1024,
             runtime_env={"env_vars": {"PYTHONPATH": str(ROOT)}},
             _system_config=LOCAL_RAY_SYSTEM_CONFIG)


def run_sweep(budget: Budget, keys: tuple[str, ...] | None = None, sweep_dir: Path | None = None,
              *, max_concurrent: int = 2, address: str | None = None, progress: bool = True,
              on_change: str = "error", num_cpus: int | None = None,
              build_tables: bool = True, carry_over: Path | None = None,
              adopt: tuple[Path, ...] = ()) -> SweepSummary:
    """Run the planned trials not yet finished; ``carry_over``: a report folder whose committed
    tables stand for the trials they match (reports.carry), which are then not run; ``adopt``:
    run folders trained by hand that are planned trials (``adopt_runs``)."""
    import ray

    from reports.carry import load

    carried = load(carry_over, budget) if carry_over is not None else None
    sweep_dir = Path(sweep_dir or default_sweep_dir(budget))
    rows = plan(budget, keys)
    write_plan(sweep_dir, budget, rows)
    if adopt:
        adopt_runs(budget, rows, sweep_dir, adopt)
    states = trial_states(budget, rows, sweep_dir, carried)
    changed = [s for s in states.values() if s.status == "changed"]
    if changed and on_change != "rerun":
        lines = [f"  {s.trial.name}: {', '.join(_changed_fields(s))}" for s in changed[:10]]
        raise SweepError(
            f"{len(changed)} trial(s) in {sweep_dir} were run with another config:\n"
            + "\n".join(lines) + "\npass --on-change rerun to move them aside and run them again, "
            "or use another --sweep-dir")
    for s in changed:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        s.run_dir.rename(s.run_dir.with_name(f"{s.run_dir.name}.stale-{stamp}"))
        s.status = "todo"
    for s in states.values():  # a new env-step budget: keep what it does not change
        if s.status == "kept":
            atomic_write(s.run_dir / TRIAL, s.trial_json)
            s.status = "done"
        elif s.status == "extend":
            old = read_trial(s.run_dir / TRIAL)["config"]["max_env_steps"]
            os.replace(s.run_dir / RESULT, s.run_dir / f"result.to-{old}.json")
            s.status = "todo"
    summary = SweepSummary(sweep_dir, rows, states,
                           skipped=[n for n, s in states.items() if s.status in ("done", "carried")])
    todo = deque(run_order(states))
    view = ProgressView(states, enabled=progress)
    if todo:
        started, cluster = connect(address, max_concurrent, num_cpus)
        limit = max_concurrent if (max_concurrent > 0) else len(todo)
        remote = ray.remote(num_cpus=1, max_retries=0)(execute_trial)
        running: dict = {}
        try:
            view.start()
            while todo or running:
                while todo and len(running) < limit:
                    st = todo.popleft()
                    st.status = "running"
                    running[remote.remote(st.cfg_json, st.trial_json, cluster)] = st
                ready, _ = ray.wait(list(running), num_returns=1, timeout=2.0)
                for ref in ready:
                    st = running.pop(ref)
                    try:
                        res = ray.get(ref)
                    except Exception as exc:  # the trial's own failure: record it, go on
                        st.status, st.error = "error", _short_error(exc)
                        summary.errors[st.trial.name] = st.error
                        st.run_dir.mkdir(parents=True, exist_ok=True)
                        atomic_write(st.run_dir / ERROR, str(exc))
                    else:
                        _land(st, res)
                        summary.ran.append(st.trial.name)
                    view.finished(st)
                view.refresh()
        except KeyboardInterrupt:
            view.stop()
            print(f"\ninterrupted: asking {len(running)} running trial(s) to checkpoint ...",
                  file=sys.stderr)
            for ref in running:
                ray.cancel(ref)
            ray.wait(list(running), num_returns=len(running), timeout=30)
            print("re-run the same command to resume the sweep", file=sys.stderr)
            raise
        finally:
            view.stop()
            if started:
                ray.shutdown()
    if build_tables:
        from reports.tables import build_tables as build

        build(sweep_dir, rows, budget, carried=carried)
    return summary


def match_runs(budget: Budget, rows: list[PlanRow], sweep_dir: Path, runs
               ) -> dict[Path, tuple[Trial | None, str]]:
    """{run folder: (the planned trial it is, or None, and why not)}: a run is a planned trial
    when its config.json equals the trial's config in every field that changes what it computes
    (the name aside; fields added to TrainConfig since it ran at their defaults)."""
    wanted = {}
    for t in unique_trials(rows):
        ident = identity(trial_config(t, budget, sweep_dir))
        ident.pop("name")
        wanted[json.dumps(ident, sort_keys=True)] = t
    out = {}
    for run in map(Path, runs):
        cfg_path = run / "config.json"
        if not cfg_path.is_file() or not (run / "actor.pt").is_file():
            out[run] = (None, "not a run folder (needs config.json and actor.pt)")
            continue
        try:
            cfg = json.loads(cfg_path.read_text())
        except (ValueError, UnicodeDecodeError):
            out[run] = (None, "config.json is not JSON")
            continue
        ident = with_defaults(cfg)
        ident.pop("name", None)
        t = wanted.get(json.dumps(ident, sort_keys=True, default=list))
        if t is not None:
            out[run] = (t, "")
            continue
        near = [w for w in wanted.values() if w.seed == cfg.get("seed")
                and w.config.values["augmentation_group"] == cfg.get("augmentation_group")]
        diff = ""
        if near:
            tgt = identity(trial_config(near[0], budget, sweep_dir))
            diff = ", ".join(sorted(k for k in set(tgt) | set(ident)
                                    if k != "name" and tgt.get(k) != ident.get(k)))
        out[run] = (None, f"no planned trial of budget {budget.name} has its config"
                    + (f" (it differs from {near[0].name} in {diff})" if diff else ""))
    return out


ADOPT_FILES = ("config.json", "metrics.csv", "checkpoint.json", "actor.pt", "model.zip")


def adopt_runs(budget: Budget, rows: list[PlanRow], sweep_dir: Path, runs) -> dict[str, str]:
    """Copy run folders trained by hand (``python -m training --preset quadruped-aug --seed 0``,
    ``make train-quadruped``) into the sweep as the planned trial they are, so that the sweep
    resumes or finishes them instead of training them again. A run is a planned trial when its
    config.json equals the trial's config in every field that changes what it computes (the
    name and the preset's name aside; fields added since it ran at their defaults). The sweep
    then treats it as its own: a run at its budget is resumed from its last checkpoint (the
    iterations after it retrained) and gets its final evaluation and result.json; an unfinished
    one trains on to the budget. A trial that already has a folder in the sweep is left as it is.
    Returns {trial: what was done}; a run that is no planned trial is a SweepError."""
    import shutil

    from training.checkpoint import checkpoint_state, other_task

    matched = match_runs(budget, rows, sweep_dir, runs)
    bad = [f"--adopt {run}: {why}" for run, (t, why) in matched.items() if t is None]
    bad += [f"--adopt {run}: no checkpoint to resume from" for run, (t, _) in matched.items()
            if t is not None and checkpoint_state(run) is None]
    for run, (t, _) in matched.items():
        other = None if t is None else other_task(run, budget.system)
        if other is not None:
            bad.append(f"--adopt {run}: trained on another {budget.system} task (task digest "
                       f"{other[0]}, the sweep's {other[1]}: the system's constants or MJCF "
                       f"changed)")
    if bad:
        raise SweepError("\n".join(bad))
    done = {}
    for run, (t, why) in matched.items():
        dest = Path(sweep_dir) / "trials" / t.name
        if dest.exists():
            done[t.name] = "kept (the sweep has its own folder)"
            continue
        tmp = dest.with_name(dest.name + ".adopting")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for n in ADOPT_FILES:
            if (run / n).is_file():
                shutil.copy2(run / n, tmp / n)
        atomic_write(tmp / "adopted.json", json.dumps({"from": str(run.resolve()),
                                                       "as": t.name}, indent=2))
        os.replace(tmp, dest)
        done[t.name] = f"adopted from {run}"
    return done


def _short_error(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return next((ln for ln in reversed(text) if ln.strip()), type(exc).__name__)[:300]


def _land(st: TrialState, res: dict) -> None:
    """Write what a (possibly remote) worker returned, if this machine does not have it yet."""
    files = res.pop("files", None)
    if files:
        st.run_dir.mkdir(parents=True, exist_ok=True)
        for name, b64 in files.items():
            data = base64.b64decode(b64)
            p = st.run_dir / name
            if not p.is_file() or p.read_bytes() != data:
                atomic_write(p, data)
    res.pop("skipped", None)
    if not (st.run_dir / RESULT).is_file():
        atomic_write(st.run_dir / RESULT, json.dumps(res, indent=2))
    st.status, st.result = "done", res


# -- progress --------------------------------------------------------------------------------
def latest_metrics(run_dir: Path) -> dict:
    """Last row and last evaluation of a run's metrics.csv (cheap: reads the file's tail)."""
    path = run_dir / "metrics.csv"
    out: dict = {}
    try:
        with open(path, "rb") as f:
            header = f.readline().decode().strip().split(",")
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 64_000))
            tail = f.read().decode(errors="ignore").splitlines()[1:]
    except OSError:
        return out
    # the headline evaluation: the cartpole's pole-stable, the quadruped's accurate jump
    ev_col = next((header.index(c) for c in ("eval_pole_stable", "eval_accurate_jump")
                   if c in header), None)
    for line in tail:
        cells = line.split(",")
        if len(cells) != len(header):
            continue
        row = dict(zip(header, cells))
        out["env_steps"] = row.get("env_steps")
        out["train"] = row.get("train_pole_stable", row.get("train_accurate_jump"))
        if ev_col is not None and cells[ev_col]:
            out["eval"] = cells[ev_col]
    return out


def _pct(v) -> str:
    try:
        return f"{float(v) * 100:.1f}%"
    except (TypeError, ValueError):
        return "-"


class ProgressView:
    """rich: a bar over trials finished and a table of the running and recent trials with their
    latest deterministic success; plain lines when not on a terminal or disabled."""

    def __init__(self, states: dict[str, TrialState], enabled: bool = True):
        from rich.console import Console

        self.states = states
        self.console = Console(stderr=True)
        self.live = None
        self.enabled = enabled
        self.recent: deque = deque(maxlen=6)
        self.total = len(states)
        self.t0 = time.time()

    def _done(self) -> int:
        return sum(s.status in ("done", "error", "carried") for s in self.states.values())

    def _render(self):
        from rich.console import Group
        from rich.progress_bar import ProgressBar
        from rich.table import Table

        done = self._done()
        t = Table(box=None, pad_edge=False)
        for col in ("trial", "state", "env steps", "train", "eval success"):
            t.add_column(col)
        for st in [s for s in self.states.values() if s.status == "running"]:
            m = latest_metrics(st.run_dir)
            t.add_row(st.trial.name, "running", str(m.get("env_steps", "-")), _pct(m.get("train")),
                      _pct(m.get("eval")))
        for st in self.recent:
            t.add_row(*self._final_cells(st))
        head = (f"trials {done}/{self.total}  ({time.time() - self.t0:.0f} s)")
        return Group(head, ProgressBar(total=max(self.total, 1), completed=done, width=50), t)

    def _final_cells(self, st: TrialState) -> list[str]:
        if st.status == "error":
            return [st.trial.name, "error", "-", "-", (st.error or "")[:60]]
        r = st.result or {}
        final = next(iter(((r.get("final") or {}).get("rates") or {}).values()), None)
        return [st.trial.name, "reached" if r.get("reached_target") else "budget",
                str(r.get("env_steps", "-")), "", _pct(final)]

    def start(self) -> None:
        if not self.enabled:
            return
        if self.console.is_terminal:
            from rich.live import Live

            self.live = Live(self._render(), console=self.console, refresh_per_second=1,
                             transient=False)
            self.live.start()
        else:
            print(f"sweep: {self._done()}/{self.total} trials already finished", file=sys.stderr)

    def refresh(self) -> None:
        if self.live is not None:
            self.live.update(self._render())

    def finished(self, st: TrialState) -> None:
        self.recent.appendleft(st)
        if self.enabled and self.live is None:
            cells = self._final_cells(st)
            print(f"[{self._done()}/{self.total}] {cells[0]}: {cells[1]}, {cells[2]} env steps, "
                  f"final eval success {cells[4]}", file=sys.stderr, flush=True)
        self.refresh()

    def stop(self) -> None:
        if self.live is not None:
            self.live.update(self._render())
            self.live.stop()
            self.live = None
