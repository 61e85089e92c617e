"""Where a ``fitsmc tune`` study lives: its name, its storage URL (SQLite in ``--out`` by
default) checked before anything is written, and ``--resume``'s recovery of trials a killed
process left running.

Changes here when the storage or the resume rules change.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from .. import config as C
from .space import TuneError


def study_name(controller: str) -> str:
    return f"fitsmc-tune-{controller}"


def default_storage(out: Path) -> str:
    return f"sqlite:///{Path(out).absolute() / 'study.db'}"


def _config_digest(cfg) -> str:
    return hashlib.sha256(json.dumps(C.config_to_dict(cfg), sort_keys=True).encode()).hexdigest()


#: the first 16 bytes of every SQLite 3 database file
SQLITE_MAGIC = b"SQLite format 3\x00"


def _check_storage(url: str, out: Path, resume: bool, explicit: bool) -> None:
    """One-line :class:`TuneError` for a storage that cannot hold the study, before ``out`` is touched:
    not an SQLAlchemy URL, ``--resume`` without a database to continue, a file that is not SQLite."""
    from sqlalchemy.engine import make_url

    flag = "--storage" if explicit else "--out"
    try:
        u = make_url(url)
    except Exception:
        raise TuneError(f"--storage {url!r}: not a database URL; give an SQLAlchemy URL such as sqlite:///DIR/study.db "
                        "or postgresql://user:pw@host/db") from None
    if not u.drivername.startswith("sqlite"):
        return
    db = Path(u.database) if u.database else None
    if db is None or str(db) == ":memory:":
        if resume:
            raise TuneError(f"--resume: {url} is an in-memory database: there is no study to continue")
        return
    if db.exists() and not db.is_file():
        raise TuneError(f"{flag} {url}: {db} is not a file")
    if resume and not db.is_file():
        raise TuneError(f"--resume: {db} does not exist, so there is no study to continue "
                        "(run without --resume first, or point --out/--storage at the study)")
    if db.is_file() and db.stat().st_size > 0:
        with open(db, "rb") as fh:
            head = fh.read(len(SQLITE_MAGIC))
        if head != SQLITE_MAGIC:
            raise TuneError(f"{flag} {url}: {db} is not an SQLite database (corrupt, or another file); "
                            "move it away or choose another --out")


def _storage(url: str):
    import optuna

    if url.startswith("sqlite:"):
        # several worker processes share one SQLite file: wait for the lock instead of failing
        return optuna.storages.RDBStorage(url, engine_kwargs={"connect_args": {"timeout": 120}})
    return optuna.storages.RDBStorage(url)


def _finished(study) -> list:
    import optuna

    S = optuna.trial.TrialState
    return [t for t in study.get_trials(deepcopy=False) if t.state in (S.COMPLETE, S.PRUNED)]


def _recover(study, names=None) -> list:
    """Trials left RUNNING by a killed process: FAIL, with their parameters enqueued again.

    Only a complete set is enqueued (every parameter of ``names``, the space's Optuna names; None
    takes any non-empty set).  A trial killed between two of its suggestions is not: enqueuing
    its first gains would fix them while the sampler drew the rest from a shifted random stream,
    a trial no uninterrupted study samples.  Its slot is sampled afresh instead, which by the
    determinism of :mod:`fitsmc.tune` (the sampler seeded by the trials finished so far) gives
    the trial the uninterrupted study has there."""
    import optuna

    S = optuna.trial.TrialState
    storage = study._storage
    retried = []
    for t in study.get_trials(deepcopy=False, states=(S.RUNNING,)):
        complete = bool(t.params) and (names is None or set(names) <= set(t.params))
        why = ("its parameters were enqueued again" if complete else
               "it was killed before all its parameters were suggested; its place is sampled afresh"
               if t.params else "it had no parameters yet; its place is sampled afresh")
        storage.set_trial_user_attr(t._trial_id, "fail_reason", f"interrupted: the process running it stopped "
                                    f"(killed); {why}")
        storage.set_trial_state_values(t._trial_id, S.FAIL)
        if complete:
            study.enqueue_trial(t.params, user_attrs={"retry_of": t.number}, skip_if_exists=False)
        retried.append(t.number)
    return retried
