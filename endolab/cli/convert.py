"""``endolab convert IN OUT``: convert a calibration file between the formats the field uses.

Formats (``--from`` / ``--to``; inferred from the suffix, and for ``.txt``, ``.xml`` and ``.json`` read
from the file's contents): ``endolab`` (endolab's JSON, with provenance), ``opencv`` (FileStorage
``.yml``/``.xml``/``.json``), ``sksurgery`` (a folder of ``calib.*.txt``, or one 4x4 ``.txt``),
``itk`` (``.tfm``/``.txt``/``.h5``, as 3D Slicer reads them), ``plus`` (PLUS configuration ``.xml``).
See :mod:`endolab.io.calibration_files` and ``docs/calibration_files.md``.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_convert_command"]


def _convert(args) -> int:
    from ..io.calibration_files import not_kept, read_calibration, write_calibration

    record = read_calibration(args.input, args.from_format, transform=args.transform)
    one = args.transform if args.transform in record.transforms else None
    written = write_calibration(record, args.output, args.to_format, transform=one)
    sys.stderr.write("".join(f"note: {line}\n" for line in not_kept(record, args.output, args.to_format)))
    sys.stdout.write("".join(f"wrote {p}\n" for p in written))
    return 0


def add_convert_command(sub) -> None:
    """Add ``convert`` to the sub-command parsers ``sub``."""
    from ..io.calibration_files import FORMATS

    conv = sub.add_parser(
        "convert",
        help="convert a calibration file between endolab, OpenCV, SciKit-Surgery, ITK/Slicer and PLUS",
        description="Convert a calibration between formats: endolab (endolab's JSON, with provenance), "
        "opencv (FileStorage .yml/.xml/.json), sksurgery (a folder of calib.*.txt, or one 4x4 .txt), itk "
        "(.tfm/.txt/.h5, as 3D Slicer reads them), plus (PLUS configuration .xml). The format is inferred "
        "from the suffix, and for .txt/.xml/.json read from the file. Units mm; transforms T_dst_src; "
        "conventions in docs/calibration_files.md.",
        epilog="examples:\n"
        "  endolab convert calibration.json calibration.yml             (to OpenCV FileStorage)\n"
        "  endolab convert calibration.json T_scope_cam.tfm --transform T_scope_cam   (to Slicer)\n"
        "  endolab convert PlusDeviceSet.xml out/ --to sksurgery           (PLUS to calib.*.txt)\n"
        "Formats that hold one transform (itk, a single .txt) need --transform NAME when there are\n"
        "several; reading one, NAME (or the file's stem, if it is T_dst_src) names it.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    conv.add_argument("input", help="calibration file (or SciKit-Surgery folder) to read")
    conv.add_argument("output", help="file (or folder) to write; replaced atomically if it exists")
    conv.add_argument("--from", dest="from_format", choices=FORMATS, help="format of INPUT")
    conv.add_argument("--to", dest="to_format", choices=FORMATS, help="format of OUTPUT")
    conv.add_argument("--transform", metavar="T_dst_src", help="the transform to write or to name")
    conv.set_defaults(func=_convert)
