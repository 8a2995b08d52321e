"""Many episodes: scenario files × scenes × forecasters × controllers × seeds, on a local
process pool (default) or a Ray cluster.

Forecasters and controllers load once per worker process (the MPC's CasADi problem is built
once), results stream back and are appended to ``episodes.jsonl`` as they finish; a rerun
runs only what is missing. The same episode key gives the same metrics on every engine and
any number of workers (episodes are seeded; controllers reset their warm start per episode).
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

from testbed import plugins
from testbed.runs.episode import EpisodeConfig, episode_key, record_base, run_episode, scenario_digest, scenario_meta
from testbed.runs.record import EpisodeRecord
from testbed.runs.pool import run_in_processes
from testbed.runs.results import append_record, finished_keys, run_lock
from testbed.runs.stopping import HardStop, RunInterrupted, stop_on_signals
from testbed.scenario.spec import Scenario


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to run. Attributes: key, scenario, forecaster and controller specs, scenario_file + hash, config."""

    key: str
    scenario: Scenario
    forecaster: str
    controller: str
    scenario_file: str
    scenario_hash: str
    config: EpisodeConfig = field(default_factory=EpisodeConfig)
    data_digest: str | None = None


def expand(scenario_file: str, scenario_hash: str, scenarios: Iterable[Scenario], forecasters: Iterable[str],
           controller: str | None = None, config: EpisodeConfig = EpisodeConfig(),
           data_digest: str | None = None) -> list[EpisodeTask]:
    """Every forecaster runs the identical scenarios (same starts, goals, seeds, windows). Scenario-major order:
    a run stopped early (or extended later) has every forecaster on the same episodes, ready to pair."""
    tasks = []
    forecasters = list(forecasters)
    for s in scenarios:
        for fc in forecasters:
            ctrl = controller or s.controller
            digest = None if s.agent_source == "synthetic" else data_digest  # a synthetic crowd reads no data
            tasks.append(EpisodeTask(episode_key(scenario_file, s, fc, ctrl), s, fc, ctrl, scenario_file, scenario_hash,
                                     config, digest))
    return tasks


def bound_threads(n: int = 1) -> None:
    """One episode per core: keep torch/BLAS/OpenMP in this worker process to ``n`` threads, so two workers
    on two cores do not thrash (the environment variables are read when torch/BLAS first load)."""
    import os

    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(n)
    if "torch" in sys.modules:  # already imported (e.g. a reused Ray worker): set it directly
        sys.modules["torch"].set_num_threads(n)



def run_task(task: EpisodeTask, data: str | None = None) -> EpisodeRecord:
    """Run one task in this process (loads the forecaster/controller once per process)."""
    from forecaster import __version__

    meta = {"loopcast_version": __version__, "scenario_file": task.scenario_file, "scenario_hash": task.scenario_hash,
            "forecaster": task.forecaster, "controller": task.controller, "seed": task.scenario.seed,
            "scene_id": task.scenario.scene_id, "scenario": scenario_meta(task.scenario),
            "scenario_digest": scenario_digest(task.scenario, task.config), "latency": task.config.latency,
            "data_digest": task.data_digest}
    base = record_base(task.scenario, task.key, meta)
    try:
        meta["simulation_code"] = plugins.simulation_code_digest(task.controller)
    except Exception as exc:  # noqa: BLE001 - an unimportable controller fails its episodes
        return EpisodeRecord(status="failed", reason=f"controller {task.controller!r} failed to load: {exc}", **base)
    shadow_name = task.config.shadow_forecaster
    try:
        fc = plugins.forecaster(task.forecaster)
        meta["forecaster_checkpoint"] = plugins.forecaster_checkpoint(task.forecaster)
        shadow = plugins.forecaster(shadow_name) if shadow_name else None
        meta.update(_shadow_meta(shadow_name))
    except Exception as exc:  # noqa: BLE001 - a bad forecaster fails its episodes, the sweep goes on
        which = f"forecaster {task.forecaster!r}" + (f" or shadow forecaster {shadow_name!r}" if shadow_name else "")
        return EpisodeRecord(status="failed", reason=f"{which} failed to load: {exc}", **base)
    try:
        ctrl = plugins.controller(task.controller, task.scenario.controller_options)
    except Exception as exc:  # noqa: BLE001
        return EpisodeRecord(status="failed", reason=f"controller {task.controller!r} failed to load: {exc}", **base)
    return run_episode(task.scenario, fc, ctrl, task.key, data, task.config, meta, shadow=shadow)


def _shadow_meta(shadow_name: str | None) -> dict:
    """The shadow forecaster's name and weights, in the record and its fingerprint (nothing without one,
    so records run before shadows existed keep matching)."""
    if not shadow_name:
        return {}
    return {"shadow_forecaster": shadow_name, "shadow_checkpoint": plugins.forecaster_checkpoint(shadow_name)}


ENGINES = ("local", "ray")


def validate_tasks(tasks: list[EpisodeTask], data: str | None = None) -> None:
    """Fail before anything runs: every forecaster and controller must load (names, options) and every
    scenario must build its world (scene id, start/goal on free ground, time window inside the video)."""
    from testbed.world.sources import make_world

    roles = {t.forecaster: "forecaster" for t in tasks}
    roles.update({t.config.shadow_forecaster: "shadow forecaster (--shadow)" for t in tasks if t.config.shadow_forecaster})
    for name in sorted(roles):
        try:
            plugins.forecaster(name)
        except Exception as exc:  # noqa: BLE001 - re-raised as one clear error
            raise ValueError(f"{roles[name]} {name!r} cannot be loaded: {exc}") from exc
    for name, opts in sorted({(t.controller, t.scenario.controller_options) for t in tasks}, key=repr):
        try:
            plugins.controller(name, opts)
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"controller {name!r} with options {dict(opts)} cannot be built: {exc}") from exc
    seen = set()
    for t in tasks:
        if t.scenario in seen:
            continue
        seen.add(t.scenario)
        make_world(t.scenario, data)


def _failed(t: EpisodeTask, reason: str) -> EpisodeRecord:
    """The record of an episode that did not finish in its worker (the worker died or raised)."""
    return EpisodeRecord(key=t.key, meta={"forecaster": t.forecaster, "controller": t.controller, "seed": t.scenario.seed,
                                          "scene_id": t.scenario.scene_id, "scenario_digest": scenario_digest(t.scenario, t.config)},
                         status="failed", reason=reason)


def usable_cpus() -> int:
    """The cores this process may run on (its affinity mask), not the machine's total."""
    import os

    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def task_fingerprint(t: EpisodeTask) -> dict:
    """What a finished episode must match to be kept on a rerun under the same key: the scenario and loop
    settings (scenario_digest), the forecaster's weights (checkpoint id), for SDD scenes the data root, and
    the controller / world / loop code (simulation_code)."""
    return {"scenario_digest": scenario_digest(t.scenario, t.config),
            "forecaster_checkpoint": plugins.forecaster_checkpoint(t.forecaster), "data_digest": t.data_digest,
            "simulation_code": plugins.simulation_code_digest(t.controller), **_shadow_meta(t.config.shadow_forecaster)}


def run_sweep(tasks: list[EpisodeTask], run_dir: str | Path, workers: int = 1, data: str | None = None,
              progress: bool = True, retry_failed: bool = False, engine: str = "local", address: str | None = None,
              force: bool = False) -> int:
    """Run every task not yet in ``run_dir``; returns how many episodes ran now.

    ``engine='local'``: in this process (``workers`` 1) or on worker processes (testbed/runs/pool.py;
    capped at the usable cores, with a warning). ``engine='ray'``: one Ray task per episode on ``address``
    (None: a local Ray with ``workers`` CPUs; 'auto' or HOST:PORT: an existing cluster). Records are
    appended as each episode finishes. Ctrl-C / SIGTERM: the running episodes finish and are saved,
    then ``RunInterrupted`` is raised; a second signal abandons them (``HardStop``). ``force``: run even
    if another live run holds the folder's lock.
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; expected one of {ENGINES}")
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if engine == "local" and workers > usable_cpus():
        warnings.warn(f"--workers {workers} is more than the {usable_cpus()} usable cores: using {usable_cpus()} "
                      f"(use --engine ray for a cluster)", stacklevel=2)
        workers = usable_cpus()
    seen: set[str] = set()
    for t in tasks:
        if t.key in seen:
            raise ValueError(f"episode key {t.key!r} is not unique: scenario {t.scenario.name!r} appears twice in "
                             f"{t.scenario_file} (scenario names must be unique per file)")
        seen.add(t.key)
    run_dir = Path(run_dir)
    with run_lock(run_dir, force=force):
        return _run_unlocked(tasks, run_dir, workers, data, progress, retry_failed, engine, address)


def pending_tasks(tasks: list[EpisodeTask], run_dir: Path, retry_failed: bool = False) -> list[EpisodeTask]:
    """The tasks without a matching finished record (failed ones count as finished unless ``retry_failed``)."""
    done = finished_keys(run_dir, retry_failed)
    todo = []
    for t in tasks:
        rec = done.get(t.key)
        if rec is None:
            todo.append(t)
            continue
        # a failed episode is kept (until --retry-failed) when its scenario is unchanged; an ok one must
        # also have run the same weights on the same data
        want = task_fingerprint(t) if rec.ok else {"scenario_digest": scenario_digest(t.scenario, t.config)}
        if any(rec.meta.get(k) != v for k, v in want.items()):
            todo.append(t)
    return todo


def _run_unlocked(tasks: list[EpisodeTask], run_dir: Path, workers: int, data: str | None, progress: bool,
                  retry_failed: bool, engine: str, address: str | None) -> int:
    todo = pending_tasks(tasks, run_dir, retry_failed)
    bar = _progress(len(tasks), len(tasks) - len(todo), progress)
    ran = 0

    def save(rec: EpisodeRecord) -> None:
        nonlocal ran
        append_record(run_dir, rec)
        ran += 1
        bar.update(1)

    try:
        with stop_on_signals() as stop:
            if engine == "ray":
                _run_ray(todo, save, workers, data, address, stop)
            elif workers == 1:
                for t in todo:
                    if stop.requested:
                        break
                    rec = run_task(t, data)
                    if stop.hard:  # a second signal reached the episode: it is not a clean run
                        raise HardStop(stop.signal_name)
                    save(rec)
            else:
                run_in_processes(todo, run_task, lambda t: (t, data), workers, on_result=lambda t, rec: save(rec),
                                 on_failure=lambda t, reason: save(_failed(t, reason)), stop=stop, setup=bound_threads)
    except HardStop:
        raise RunInterrupted(ran, len(todo) - ran, str(run_dir), hard=True) from None
    finally:
        bar.close()
    if stop.requested:
        raise RunInterrupted(ran, len(todo) - ran, str(run_dir))
    return ran


def _ray_task(task: EpisodeTask, data) -> EpisodeRecord:
    bound_threads()
    return run_task(task, data)


def _run_ray(todo: list[EpisodeTask], save, workers: int, data, address: str | None, stop) -> None:
    """At most ``workers`` episodes in flight, so a stop request leaves few to finish; a crashed task fails alone."""
    try:
        import ray
    except ImportError as exc:
        raise ValueError("engine 'ray' needs Ray: pip install 'loopcast[ray]'") from exc
    started = not ray.is_initialized()
    if started:
        kwargs = {"address": address} if address else {"num_cpus": workers}
        ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False, **kwargs)
    window = max(workers, int(ray.cluster_resources().get("CPU", workers)))
    pending: dict = {}
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        data_ref = ray.put(data)  # shipped once, shared by every task
        queue = list(reversed(todo))
        while queue or pending:
            while queue and not stop.requested and len(pending) < window:
                t = queue.pop()
                pending[remote.remote(t, data_ref)] = t
            if not pending:
                break
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                t = pending.pop(ref)
                try:
                    rec = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a crashed worker fails its episode only
                    rec = _failed(t, f"worker died: {type(exc).__name__}: {exc}")
                save(rec)
    except HardStop:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def _progress(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="episodes", unit="ep", disable=not enabled, file=sys.stderr)
