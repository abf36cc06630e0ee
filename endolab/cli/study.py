"""``endolab study run|status|report|list``: Monte-Carlo studies from the command line.

:func:`add_study_commands` adds them to ``endolab``'s parser. STUDY is a name of the experiments'
catalogue (``endolab study list``; :data:`endolab.experiments.catalogue.STUDIES`) or a
``module:function`` path to a :class:`~endolab.studies.Study` or a factory ``factory(fast) -> Study``.
"""

from __future__ import annotations

import functools
import sys

from ..experiments.catalogue import STUDIES

__all__ = ["add_study_commands"]


def _help(parser, _args) -> int:
    parser.print_help()
    return 2


def _study(args):
    return STUDIES.get(args.study, fast=args.fast)


def _run(args) -> int:
    from ..studies import run_study

    study = _study(args)
    client = args.scheduler or "local"
    r = run_study(
        study,
        store=args.store,
        client=client,
        n_workers=args.workers,
        chunk_size=args.chunk_size,
        progress=not args.quiet,
        retry_errors=args.retry_errors,
    )
    for line in r.quarantined:
        sys.stdout.write(f"{study.name}: quarantined part {line}\n")
    if r.n_run == 0 and not r.n_elsewhere:
        sys.stdout.write(f"{study.name}: all {r.n_trials} trials already in {r.path}; nothing to run\n")
    else:
        sys.stdout.write(
            f"{study.name}: ran {r.n_run} trials ({r.n_failed} failed, {r.n_skipped} already stored) in "
            f"{r.wall_s:.1f} s on {r.scheduler}; results in {r.path}\n"
        )
    if r.n_elsewhere:
        sys.stdout.write(
            f"{study.name}: {r.n_elsewhere} trials were being run by another run on this store\n"
        )
    return 0


def _status(args) -> int:
    from ..studies import study_status

    s = study_status(_study(args), args.store)
    state = "" if s["exists"] else " (not started)"
    if s["manifest_missing"]:
        state = " (manifest.json is missing: 'study run' writes it again; parts checked against the study)"
    lines = [
        ("study", f"{s['name']} ({s['study_id']})"),
        ("store", s["path"] + state),
        ("trials", f"{s['n_done']} of {s['n_trials']} done, {s['n_failed']} failed, {s['n_left']} left"),
        ("parts", str(s["n_parts"])),
        ("trial time", f"{s['trial_time_s']:.1f} s (sum of the trials' own run times)"),
        ("code", ", ".join(s["code_versions"]) or "-"),
        ("updated", s["updated_utc"] or "-"),
    ]
    if s["first_error"]:
        lines.append(("first error", s["first_error"]))
    lines += [("quarantined", f"{name}: {why}") for name, why in s["quarantined"]]
    width = max(len(k) for k, _ in lines)
    sys.stdout.write("".join(f"{k:<{width}}  {v}\n" for k, v in lines))
    return 0


def _report(args) -> int:
    import pandas as pd

    from ..studies import load_results, summary_table

    study = _study(args)
    df = load_results(study, args.store)
    if df.empty:
        sys.stdout.write(f"{study.name}: no results in the store yet; run 'endolab study run {args.study}'\n")
        return 1
    table = summary_table(df, study.parameter_names, columns=args.columns)
    if args.csv:
        table.to_csv(args.csv, index=False)
        sys.stdout.write(f"wrote {args.csv}\n")
    with pd.option_context("display.max_rows", None, "display.max_columns", None, "display.width", 200):
        sys.stdout.write(table.to_string(index=False, float_format=lambda v: f"{v:.4g}") + "\n")
    return 0


def _list(_args) -> int:
    names = STUDIES.names()
    width = max(len(k) for k in names)
    sys.stdout.write("".join(f"{k:<{width}}  {v}\n" for k, v in sorted(names.items())))
    return 0


def _common(p, *, fast_help: str = "the reduced study (as the tests and FAST notebooks run it)") -> None:
    p.add_argument(
        "study", metavar="STUDY", help="a registered name (see 'endolab study list') or module:function"
    )
    p.add_argument(
        "--store",
        help="store root directory (default: $ENDOLAB_STUDIES_DIR, else studies/ in the current directory)",
    )
    p.add_argument("--fast", action="store_true", help=fast_help)


def add_study_commands(sub) -> None:
    """Add ``study`` and its actions to the ``endolab`` sub-command parsers ``sub``."""
    study = sub.add_parser("study", help="Monte-Carlo studies on Dask: run, status, report, list")
    actions = study.add_subparsers(dest="study_action", metavar="ACTION")
    study.set_defaults(func=functools.partial(_help, study))

    run = actions.add_parser("run", help="run the trials not yet stored (resumes an interrupted study)")
    _common(run)
    run.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="Dask scheduler address (tcp://host:8786), 'local' (a LocalCluster, default) or 'inprocess'",
    )
    run.add_argument(
        "--workers", type=int, help="LocalCluster worker processes (default: this machine's CPUs)"
    )
    run.add_argument("--chunk-size", type=int, help="trials per task (default: adaptive)")
    run.add_argument("--retry-errors", action="store_true", help="run the failed trials again")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_run)

    st = actions.add_parser("status", help="how many trials are done, failed and left")
    _common(st)
    st.set_defaults(func=_status)

    rep = actions.add_parser("report", help="mean, sd and count of every result per grid point")
    _common(rep)
    rep.add_argument("--columns", nargs="+", metavar="COL", help="result columns to summarise (default: all)")
    rep.add_argument("--csv", metavar="FILE", help="also write the table as CSV")
    rep.set_defaults(func=_report)

    ls = actions.add_parser("list", help="the registered studies")
    ls.set_defaults(func=_list)
