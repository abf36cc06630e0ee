"""``endolab record-dataset PAPER --out DIR``: record a paper's simulated session (the ones in ``data/``).

Each paper's recorder plays its protocol through the NDI emulator process and the real driver and
writes a crash-safe session folder (:mod:`endolab.io.session`); ``data/README.md`` lists the shipped
ones with their checksums, which this command prints for the new folder.
"""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["add_dataset_commands"]


def _record_dataset(args) -> int:
    from ..experiments.catalogue import DATASETS
    from ..io.session import replace_session_folder, session_checksum
    from ..plugins import resolve

    dataset = DATASETS[args.paper]
    params = resolve(dataset.params, "dataset")(args.seed)
    record = resolve(dataset.recorder, "dataset")
    path = replace_session_folder(args.out, force=args.force)
    info = {**record(params, path, progress=not args.quiet), "sha256": session_checksum(path)}
    sys.stdout.write(json.dumps(info) + "\n")
    return 0


def add_dataset_commands(sub) -> None:
    """Add ``record-dataset`` to the sub-command parsers ``sub``."""
    from ..experiments.catalogue import DATASETS

    lines = "\n".join(f"  {k}  {d.description}; shipped as data/{d.folder}" for k, d in DATASETS.items())
    rec = sub.add_parser(
        "record-dataset",
        help="record a paper's simulated session through the NDI emulator (the datasets in data/)",
        description=f"Record a paper's session through the NDI emulator and the driver.\n\n{lines}",
        epilog="example: endolab record-dataset 001 --out /tmp/board_motion_001  (compare the printed "
        "sha256 with data/README.md's)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    rec.add_argument("paper", choices=sorted(DATASETS), help="the paper: 000, 001 or 002")
    rec.add_argument("--out", required=True, help="the session folder to create (must not exist)")
    rec.add_argument("--seed", type=int, help="the world's seed (default: the shipped dataset's)")
    rec.add_argument("--force", action="store_true", help="replace an existing folder")
    rec.add_argument("--quiet", action="store_true", help="no progress bars")
    rec.set_defaults(func=_record_dataset)
