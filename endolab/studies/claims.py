"""Runs that share a store share its work: each claims a block of trials before it computes it.

Two ``run_study`` calls on one store (two terminals, two machines on a shared disk, a resumed run
beside one still going) must not both compute every trial. The trials of a study, in the order of
:meth:`~endolab.studies.Study.keys`, are cut into fixed **blocks** of ``block_size`` trials (1 for
studies of up to 2048 trials; every run computes the same blocks); a run takes a chunk's worth of
blocks at a time, and only blocks no live run holds.

Layout, beside the parts (``<store>/<name>-<id>/claims/``)::

    claims.json          {"block_size": B, "blocks": {"<block>": "<run id>", ...}}
    .lock                held for a moment while a run reads and rewrites claims.json
    run-<run id>.lock    held by each run for its whole life

A run holds its ``run-*.lock`` with ``flock`` until it has stored its last rows; the kernel releases it
when the process dies, however it dies. So a block claimed by a run whose lock is free belongs to a
finished or killed run: the run that finds it reads the store again (what the dead run stored is
done) and takes the rest over. Nothing is ever claimed by two live runs, and a killed run's trials are
run again, once.

Where ``flock`` does not exist (Windows) claims are off: runs on one store then compute every trial
each (the store keeps the newest row of each, so nothing is wrong, only duplicated).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

from ..errors import InputError
from ..io import study_files
from ..io.provenance import worker_name

__all__ = ["Claims", "block_size", "MAX_BLOCKS"]

#: Most blocks a study is cut into (claims.json stays small: one entry per block claimed).
MAX_BLOCKS = 2048


def block_size(n_trials: int) -> int:
    """Trials per claimed block: 1 up to :data:`MAX_BLOCKS` trials, then enough for that many blocks."""
    return max(1, math.ceil(n_trials / MAX_BLOCKS))


class Claims:
    """This run's share of a study's pending trials (see the module docstring).

    Parameters
    ----------
    folder : pathlib.Path
        The store's ``claims/`` folder (created).
    keys : list of (int, int)
        Every trial of the study, in :meth:`Study.keys` order.
    pending : list of (int, int)
        The trials this run would compute (not yet stored), in that order.
    stored : callable
        ``stored() -> set of keys`` now in the store (read again when a dead run's claims are found).
    """

    def __init__(self, folder: Path, keys: list, pending: list, stored: Callable[[], set]):
        self.enabled = study_files.locks_supported()
        self.folder, self.stored = Path(folder), stored
        self.size = block_size(len(keys))
        position = {k: i for i, k in enumerate(keys)}
        self.blocks: dict[int, list] = {}
        for k in pending:
            self.blocks.setdefault(position[k] // self.size, []).append(k)
        self.order = sorted(self.blocks)
        self.next_block = 0
        self.taken: set[int] = set()
        self.skipped: list[int] = []
        self.run_id = f"{worker_name().replace(':', '-').replace('/', '-')}-{time.time_ns()}"
        self.dead_seen: set[str] = set()
        self._lock = None
        if self.enabled:
            study_files.make_store_dir(self.folder)
            self._lock = study_files.hold_lock(self.folder / f"run-{self.run_id}.lock")

    def take(self, n: int) -> list:
        """Claim free blocks until they hold at least ``n`` pending trials; their trials (may be empty).

        Blocks a live run holds are passed over and looked at again when nothing else is left (their
        run may have died meanwhile).
        """
        if not self.enabled:
            return self._pass(n, lambda b: True)
        with study_files.locked(self.folder / ".lock"):
            claims = self._read()
            owners = {r for r in claims["blocks"].values() if r != self.run_id}
            live = {r for r in owners if study_files.lock_is_held(self.folder / f"run-{r}.lock")}
            if owners - live - self.dead_seen:  # a run ended since we last looked: what it stored is done
                stored = self.stored()
                for b, keys in self.blocks.items():
                    if b not in self.taken:
                        self.blocks[b] = [k for k in keys if k not in stored]
                for r in owners - live - self.dead_seen:
                    study_files.remove_file(self.folder / f"run-{r}.lock")  # a killed run's, left behind
                self.dead_seen |= owners - live
            mine: list[int] = []

            def free(b: int) -> bool:
                if claims["blocks"].get(str(b)) in live:
                    return False
                mine.append(b)
                return True

            keys = self._pass(n, free)
            for b in mine:
                claims["blocks"][str(b)] = self.run_id
            if mine:
                study_files.write_json_file(self.folder / "claims.json", claims, durable=False)
        return keys

    def _pass(self, n: int, free: Callable[[int], bool]) -> list:
        keys: list = []
        while len(keys) < n and self.next_block < len(self.order):
            b = self.order[self.next_block]
            self.next_block += 1
            if not self.blocks[b]:
                continue
            if free(b):
                keys += self._claim(b)
            else:
                self.skipped.append(b)
        kept = []
        for b in self.skipped:  # held by another run when we came to them
            if self.blocks[b] and len(keys) < n and free(b):
                keys += self._claim(b)
            elif self.blocks[b]:
                kept.append(b)
        self.skipped = kept
        return keys

    def _claim(self, b: int) -> list:
        self.taken.add(b)
        return self.blocks[b]

    @property
    def n_elsewhere(self) -> int:
        """Pending trials this run left to other live runs (held by them when it ran out of work)."""
        return sum(len(self.blocks[b]) for b in self.skipped)

    def _read(self) -> dict:
        try:
            claims = study_files.read_json_file(self.folder / "claims.json", "claims file")
        except InputError:  # a damaged claims file only loses the sharing: start it again
            claims = None
        ok = isinstance(claims, dict) and claims.get("block_size") == self.size
        if not ok or not isinstance(claims.get("blocks"), dict):
            claims = {"block_size": self.size, "blocks": {}}
        return claims

    def release(self) -> None:
        """End of the run (after its last rows are stored): its claims become free."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None
