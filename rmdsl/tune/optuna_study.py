"""The search's Optuna study: its storage, sampler and pruner, asking trials, and who runs which trial.

Everything rmdsl does with Optuna goes through :class:`Search`, so the rest
of the tuner handles plain data (trial numbers, parameter values, steps).
Optuna is used through its ask-and-tell interface: the driver
(:mod:`rmdsl.tune.search`) asks a trial, trains its runs on the sweep's
workers, reports each evaluation as an intermediate value, asks the pruner
and tells the result; so a trial's state lives in the storage, which any
number of drivers may share (a server URL for many machines).

**The same search on a rerun.** The tuning file's identity
(:meth:`~rmdsl.tune.tuning_file.Tuning.identity`: tasks, method, settings,
space, objective, seeds) is stored with the study when it is created; a
rerun that differs in any of it is refused, naming what changed, so one
study never mixes two spaces or two objectives. ``trials`` may grow.

**Who runs a trial.** A driver records itself as a trial's owner (host,
pid, session and a heartbeat, :data:`OWNER`) and clears the record when it
stops. A trial still ``RUNNING`` in the storage whose owner is gone (a
process on this host that no longer exists, a heartbeat older than
:data:`OWNER_STALE` seconds, or a cleared record) was interrupted: the next
driver resumes it, with the same number, parameters and run directories.

**Samplers with a seed** are seeded with ``seed + the number of trials in
the storage`` when a driver starts: a resumed search does not draw the
first session's values again, and the same history gives the same draws.
"""

from __future__ import annotations

import os
import socket
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution
from optuna.trial import TrialState

from rmdsl.errors import RmdslError
from rmdsl.tune.space import Dimension
from rmdsl.tune.tuning_file import Tuning

__all__ = ["COMPLETE", "FAIL", "IDENTITY", "OWNER", "PRUNED", "RUNNING", "Search", "TrialInfo", "open_search"]

#: Study attribute: the tuning file's identity.
IDENTITY = "rmdsl_tuning"
#: Trial attributes: the driver running it; the step it was pruned at; why it failed; its runs' ids.
OWNER = "rmdsl_owner"
PRUNED_AT = "rmdsl_pruned_at"
ERROR = "rmdsl_error"
#: Study attribute: --confirm's ranking.
CONFIRMED = "rmdsl_confirm"
#: Seconds between an owner's heartbeats, and after which a silent owner on another host is presumed gone.
OWNER_BEAT = 15.0
OWNER_STALE = 120.0

COMPLETE, PRUNED, FAIL, RUNNING, WAITING = "complete", "pruned", "failed", "running", "waiting"
_STATES = {TrialState.COMPLETE: COMPLETE, TrialState.PRUNED: PRUNED, TrialState.FAIL: FAIL,
           TrialState.RUNNING: RUNNING, TrialState.WAITING: WAITING}


@dataclass(frozen=True)
class TrialInfo:
    """One trial as the storage has it (plain data).

    Attributes:
        number: Its number (``trials/<number>``).
        state: ``complete``, ``pruned``, ``failed``, ``running`` or ``waiting``.
        values: Its config values by key (the space's, categorical labels mapped back).
        value: Its objective value (complete; pruned: the last intermediate one), or ``None``.
        intermediate: Step -> value reported so far.
        pruned_at: The step it was pruned at.
        error: Why it failed.
        owner: The driver recorded as running it (host, pid, session, beat), or ``None``.
        started: When it started (seconds since the epoch), or ``None``.
        duration: Seconds from start to end, for a finished trial.
    """

    number: int
    state: str
    values: dict
    value: float | None
    intermediate: dict
    pruned_at: int | None
    error: str
    owner: dict | None
    started: float | None
    duration: float | None

    def owner_gone(self, now: float | None = None) -> bool:
        """Whether a ``running`` trial's owner has stopped (see the module docstring)."""
        owner = self.owner
        if not isinstance(owner, dict) or not owner:
            return True
        beat = owner.get("beat")
        if not isinstance(beat, (int, float)) or (now or time.time()) - beat > OWNER_STALE:
            return True
        if owner.get("host") == socket.gethostname():
            return not _alive(owner.get("pid"))
        return False


def _alive(pid: Any) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


def distribution(d: Dimension):
    """The Optuna distribution of a dimension."""
    if d.kind == "categorical":
        return CategoricalDistribution(d.labels())
    if d.kind == "int":
        return IntDistribution(int(d.low), int(d.high), log=d.log, step=int(d.step or 1))
    return FloatDistribution(float(d.low), float(d.high), log=d.log, step=None if d.step is None else float(d.step))


def _sampler(tuning: Tuning, offset: int):
    spec = tuning.sampler
    seed = None if spec.seed is None else (spec.seed + offset) % 2**32
    if spec.name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    with warnings.catch_warnings():  # multivariate TPE and the constant liar are "experimental" in Optuna's words
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        # The constant liar makes trials running at once (--workers) draw apart instead of alike.
        return optuna.samplers.TPESampler(n_startup_trials=spec.startup_trials, seed=seed, multivariate=True,
                                          constant_liar=True)


def _pruner(tuning: Tuning):
    spec = tuning.pruner
    if spec.name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=spec.startup_trials, n_warmup_steps=spec.warmup_steps)
    if spec.name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=spec.min_steps, reduction_factor=spec.reduction_factor)
    return optuna.pruners.NopPruner()


def _quiet() -> None:
    # rmc tune says what happens itself; Optuna's INFO lines ("Trial 3 finished ...") would say it twice.
    optuna.logging.set_verbosity(optuna.logging.WARNING)


class Search:
    """The Optuna study of a tuning file (made by :func:`open_search`)."""

    def __init__(self, tuning: Tuning, study: optuna.Study, storage) -> None:
        self.tuning = tuning
        self.study = study
        self._storage = storage
        self._study_id = storage.get_study_id_from_name(study.study_name)
        self._dimensions = {d.key: d for d in tuning.space}
        self._fixed = {d.key: distribution(d) for d in tuning.space}

    # -- reading ---------------------------------------------------------------
    def trials(self) -> list[TrialInfo]:
        """Every trial, by number."""
        return [self._info(t) for t in self.study.get_trials(deepcopy=False)]

    def _info(self, t) -> TrialInfo:
        values = {}
        for key, param in t.params.items():
            d = self._dimensions.get(key)
            values[key] = d.value(param) if d is not None else param
        state = _STATES.get(t.state, str(t.state))
        value = t.value if t.state == TrialState.COMPLETE else None
        if t.state == TrialState.PRUNED and t.intermediate_values:
            value = t.intermediate_values[max(t.intermediate_values)]
        started = t.datetime_start.timestamp() if t.datetime_start else None
        duration = t.duration.total_seconds() if t.duration is not None else None
        pruned = t.user_attrs.get(PRUNED_AT)
        return TrialInfo(t.number, state, values, value, dict(t.intermediate_values),
                         pruned if isinstance(pruned, int) else None, str(t.user_attrs.get(ERROR, "")),
                         t.user_attrs.get(OWNER), started, duration)

    def confirmed(self) -> dict | None:
        """--confirm's record (seeds, and the ranking as ``[[trial, value], ...]``), if one was made."""
        record = self.study.user_attrs.get(CONFIRMED)
        return record if isinstance(record, dict) else None

    def record_confirmed(self, record: dict) -> None:
        self.study.set_user_attr(CONFIRMED, record)

    # -- running trials --------------------------------------------------------------
    def ask(self) -> tuple[optuna.trial.Trial, dict]:
        """A new trial (an enqueued one first) and its config values."""
        trial = self.study.ask(fixed_distributions=self._fixed)
        return trial, self.values_of(trial.params)

    def attach(self, number: int) -> optuna.trial.Trial:
        """The trial ``number``, to report and tell (a ``running`` one another driver left)."""
        trial_id = self._storage.get_trial_id_from_study_id_trial_number(self._study_id, number)
        return optuna.trial.Trial(self.study, trial_id)

    def values_of(self, params: dict) -> dict:
        """Config values from a trial's parameters."""
        return {key: self._dimensions[key].value(p) for key, p in params.items() if key in self._dimensions}

    def own(self, trial: optuna.trial.Trial, session: str) -> None:
        """Records this process as the trial's owner, with a fresh heartbeat."""
        trial.set_user_attr(OWNER, {"host": socket.gethostname(), "pid": os.getpid(), "session": session,
                                    "beat": time.time()})

    def release(self, trial: optuna.trial.Trial) -> None:
        """Clears the owner record (the trial stopped unfinished: the next driver resumes it)."""
        trial.set_user_attr(OWNER, {})

    @staticmethod
    def report(trial: optuna.trial.Trial, step: int, value: float) -> bool:
        """Reports the value at ``step``; returns whether the pruner stops the trial there."""
        trial.report(value, step)
        return trial.should_prune()

    def complete(self, trial: optuna.trial.Trial, value: float) -> None:
        self.study.tell(trial, value)

    def prune(self, trial: optuna.trial.Trial, step: int) -> None:
        trial.set_user_attr(PRUNED_AT, int(step))
        self.study.tell(trial, state=TrialState.PRUNED)

    def fail(self, trial: optuna.trial.Trial, why: str) -> None:
        trial.set_user_attr(ERROR, why[:2000])
        self.study.tell(trial, state=TrialState.FAIL)


def _differences(stored: dict, now: dict) -> list[str]:
    out = []
    for key in sorted(set(stored) | set(now)):
        if stored.get(key) != now.get(key):
            out.append(f"{key}: the search has {stored.get(key)!r}, the file now says {now.get(key)!r}")
    return out


def _storage(url: str):
    try:
        return optuna.storages.RDBStorage(url)
    except Exception as exc:  # noqa: BLE001 - SQLAlchemy and the drivers raise many kinds for a bad URL or server
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RmdslError(f"cannot open the Optuna storage {url}: {type(exc).__name__}: {first}") from None


def open_search(tuning: Tuning, create: bool = True) -> Search:
    """The study of ``tuning`` in its storage: created (with its identity and enqueued trials) or checked.

    Args:
        tuning: The tuning file.
        create: Make the study when the storage lacks it (else that is an error).

    Raises:
        RmdslError: The storage cannot be opened, has no such study (``create`` false), or holds a study of
            this name made from another tuning file (what differs is listed).
    """
    _quiet()
    missing = RmdslError(f"no search {tuning.name!r} in {tuning.storage} yet: run rmc tune {tuning.path} first")
    if tuning.storage.startswith("sqlite:///"):
        file = Path(tuning.storage[len("sqlite:///"):])
        if not create and not file.is_file():
            raise missing  # opening it would make an empty database
        file.parent.mkdir(parents=True, exist_ok=True)
    storage = _storage(tuning.storage)
    names = {s.study_name for s in storage.get_all_studies()}
    if tuning.name not in names and not create:
        raise missing
    existing = tuning.name in names
    offset = storage.get_n_trials(storage.get_study_id_from_name(tuning.name)) if existing else 0
    study = optuna.create_study(storage=storage, study_name=tuning.name, direction=tuning.objective.direction,
                                sampler=_sampler(tuning, offset), pruner=_pruner(tuning), load_if_exists=True)
    identity = tuning.identity()
    stored = study.user_attrs.get(IDENTITY)
    if stored is None:
        if study.trials:
            raise RmdslError(f"the study {tuning.name!r} in {tuning.storage} was not made by rmc tune; give another name")
        study.set_user_attr(IDENTITY, identity)
        for values in tuning.enqueue:
            study.enqueue_trial({k: tuning.dimension(k).param(v) for k, v in values.items()})
    elif stored != identity:
        diff = _differences(stored, identity)
        raise RmdslError(
            f"{tuning.path}: the search {tuning.name!r} in {tuning.storage} was made from another tuning file:\n  "
            + "\n  ".join(diff) + "\n  change the file back, or give another name (or out) for a new search"
        )
    if [d.value for d in study.directions] != [getattr(optuna.study.StudyDirection, tuning.objective.direction.upper())
                                               .value]:
        raise RmdslError(f"the study {tuning.name!r} in {tuning.storage} optimises in another direction")
    return Search(tuning, study, storage)
