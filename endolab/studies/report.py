"""Reading a study's results back: the rows, the state of the run, a summary over the grid."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import InputError
from .core import RESERVED_COLUMNS, Study
from .store import StudyStore

__all__ = ["load_results", "study_status", "summary_table", "result_columns"]


def _store(study, store) -> StudyStore:
    if isinstance(study, StudyStore):
        return study
    return StudyStore.for_study(study, store)


def load_results(study, store=None, *, ok_only: bool = False) -> pd.DataFrame:
    """Every stored trial of ``study`` (a :class:`Study` or a :class:`StudyStore`), one row each.

    Parameters
    ----------
    study : Study or StudyStore
    store : str or pathlib.Path, optional
        Store root (default ``$ENDOLAB_STUDIES_DIR`` or ``./studies``; ignored for a ``StudyStore``).
    ok_only : bool
        Drop the trials that raised.
    """
    st = _store(study, store)
    df = st.load(study=study if isinstance(study, Study) else None)
    return df[df.status == "ok"].reset_index(drop=True) if ok_only else df


def result_columns(df: pd.DataFrame, parameters) -> list[str]:
    """The numeric result columns of a results table (neither parameters nor bookkeeping)."""
    skip = set(parameters) | set(RESERVED_COLUMNS)
    return [
        c
        for c in df.columns
        if c not in skip and pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c])
    ]


def study_status(study: Study, store=None) -> dict:
    """How far ``study`` has got: trials stored, failed, left; parts; code versions; times.

    Returns
    -------
    dict
        ``name, study_id, path, exists, n_trials, n_done, n_ok, n_failed, n_left, n_parts,
        trial_time_s`` (sum of the trials' own run times), ``code_versions`` (``version@commit``
        strings seen), ``first_error`` (type and message of one failure, or None), ``updated_utc``
        (when the newest stored batch was written), ``manifest_missing`` (parts but no manifest: the
        parts are counted against ``study``), ``quarantined`` (``[(part name, why), ...]`` of the
        parts in ``parts/quarantine/``: damaged or another study's, not counted).
    """
    if not isinstance(study, Study):
        raise InputError(f"study must be an endolab.studies.Study; got {type(study).__name__}")
    st = StudyStore.for_study(study, store)
    parts = st.part_files()
    df = st.load(study=study) if st.exists or parts else pd.DataFrame(columns=list(RESERVED_COLUMNS))
    failed = df[df.status != "ok"]
    versions = sorted(
        {
            f"{v}@{str(c)[:12] if isinstance(c, str) else 'no-git'}"
            for v, c in zip(df.get("code_version", []), df.get("git_commit", []), strict=True)
        }
    )
    return {
        "name": study.name,
        "study_id": study.study_id,
        "path": str(st.path),
        "exists": st.exists,
        "n_trials": study.n_trials,
        "n_done": len(df),
        "n_ok": int((df.status == "ok").sum()),
        "n_failed": len(failed),
        "n_left": study.n_trials - len(df),
        "n_parts": len(st.part_files()),
        "trial_time_s": float(np.nansum(df["elapsed_s"].to_numpy(float))) if len(df) else 0.0,
        "code_versions": versions,
        "first_error": (
            f"{failed.error_type.iloc[0]}: {failed.error_message.iloc[0]}" if len(failed) else None
        ),
        "updated_utc": _last_write(df, st),
        "manifest_missing": bool(parts) and not st.exists,
        "quarantined": [(p.name, why) for p, why in st.quarantine()],
    }


def _last_write(df: pd.DataFrame, st: StudyStore):
    stamps = [v for v in df.get("finished_utc", []) if isinstance(v, str)]
    if stamps:
        return max(stamps)
    return st.manifest().get("updated_utc") if st.exists else None


def summary_table(df: pd.DataFrame, by, columns=None) -> pd.DataFrame:
    """Mean, standard deviation and count of each result column per grid point, and the failures.

    Parameters
    ----------
    df : pandas.DataFrame
        Results (:func:`load_results`).
    by : list of str
        Grouping columns, usually the study's :attr:`~Study.parameter_names`.
    columns : list of str, optional
        Result columns to summarise (default: every numeric result column).

    Returns
    -------
    pandas.DataFrame
        One row per group: ``n_trials``, ``n_failed``, and ``<col>_mean``, ``<col>_sd``, ``<col>_n``
        (over the trials that gave a finite value).
    """
    by = [b for b in by if b in df.columns]
    if not by:
        raise InputError(
            f"by must name grid parameters present in the results; got {by} for columns {list(df.columns)}"
        )
    cols = result_columns(df, by) if columns is None else list(columns)
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise InputError(f"columns {missing} are not in the results; choose from {result_columns(df, by)}")
    g = df.groupby(by, sort=False, dropna=False)
    out = pd.DataFrame({"n_trials": g.size(), "n_failed": g["status"].agg(lambda s: int((s != "ok").sum()))})
    for c in cols:
        out[f"{c}_mean"] = g[c].mean()
        out[f"{c}_sd"] = g[c].std()
        out[f"{c}_n"] = g[c].count()
    return out.reset_index()
