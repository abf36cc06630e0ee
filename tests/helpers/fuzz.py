"""The hypothesis settings every fuzz target uses (``tests/test_fuzz_data.py``, ``tests/test_ndi_fuzz.py``).

Derandomized (the same cases every run, whatever the load), without deadlines, without an example
database, and with the too-slow health check suppressed, so that a loaded machine cannot fail a target.
``ENDOLAB_FUZZ_EXAMPLES=N`` (``make fuzz``) runs N cases per target.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

_EXAMPLES = int(os.environ.get("ENDOLAB_FUZZ_EXAMPLES", "0") or 0)


def fuzz(n: int):
    """Settings of a target: ``n`` cases in ``make test``, ``ENDOLAB_FUZZ_EXAMPLES`` if that is set."""
    return settings(
        max_examples=_EXAMPLES or n,
        derandomize=True,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow],
    )
