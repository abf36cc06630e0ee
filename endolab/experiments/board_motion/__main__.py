"""``python -m endolab.experiments.board_motion --record data/board_motion_001``: record the session."""

from .run import main

raise SystemExit(main())
