"""Population snapshots for the swarm views: every agent's latest value of one field at each time step.

The phase circle and the order parameter need all N agents at one time, but messages arrive one agent at a
time (and, live, not all of a step at once). `Snapshot` holds each agent's newest value and emits a frame per
*complete* time step, the way a zero-order hold would show it — shared by the live viewer and replay.
"""

from __future__ import annotations

import math

import numpy as np

NAN = math.nan


class Snapshot:
    """One field of every agent of a family, held between messages so each time step has a full picture.

    A time is complete once every agent heard so far has reported at or after it; frames are emitted only for
    complete times (so a live view shows each step once, whole), except that no more than ``HOLD`` distinct
    times wait (an agent that fell silent cannot stall the view) and ``final`` flushes everything.
    """

    HOLD = 64

    def __init__(self) -> None:
        self.ids: list[str] = []
        self._col: dict[str, int] = {}
        self.latest = np.empty(0)  # each agent's value at the last emitted time
        self.newest = np.empty(0)  # each agent's newest time heard
        self._rows: list[tuple[np.ndarray, np.ndarray, int, np.ndarray]] = []
        self._held = (np.empty(0), np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0))

    def push(self, agent: str, t: np.ndarray, wall: np.ndarray, values: np.ndarray) -> None:
        col = self._col.get(agent)
        if col is None:
            col = self._col[agent] = len(self.ids)
            self.ids.append(agent)
        self._rows.append((t, wall, col, values))

    def _gather(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        rows, self._rows = self._rows, []
        t, wall, col, val = self._held
        if rows:
            t = np.concatenate([t, *(np.asarray(r[0], np.float64) for r in rows)])
            wall = np.concatenate([wall, *(np.asarray(r[1], np.int64) for r in rows)])
            col = np.concatenate([col, *(np.full(len(r[0]), r[2]) for r in rows)])
            val = np.concatenate([val, *(np.asarray(r[3], np.float64) for r in rows)])
        return t, wall, col, val

    def frames(self, max_cells: int, final: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times, wall per time, F×N values): every agent's latest value at each complete time (zero-order hold).

        Frames are thinned evenly so that F·N stays under ``max_cells``; the last frame is always kept.
        """
        n = len(self.ids)
        t, wall, col, val = self._gather()
        self.newest = np.concatenate([self.newest, np.full(n - len(self.newest), -np.inf)])
        np.maximum.at(self.newest, col, t)
        times, row = np.unique(t, return_inverse=True)
        cut = len(times) if final else max(int(np.searchsorted(times, self.newest.min(), "right")),
                                            len(times) - self.HOLD)
        held = row >= cut
        self._held = (t[held], wall[held], col[held], val[held])
        times, keep_rows = times[:cut], ~held
        row, col, val, wall = row[keep_rows], col[keep_rows], val[keep_rows], wall[keep_rows]
        latest = np.concatenate([self.latest, np.full(n - len(self.latest), NAN)])
        if not len(times):
            self.latest = latest
            return np.empty(0), np.empty(0, np.int64), np.empty((0, n))
        grid = np.full((len(times), n), NAN)
        grid[row, col] = val  # a repeated (time, agent) keeps its last arrival
        frame_wall = np.zeros(len(times), np.int64)
        np.maximum.at(frame_wall, row, wall)
        grid = np.vstack([latest[None, :], grid])
        filled = np.where(np.isnan(grid), 0, np.arange(len(grid))[:, None])
        grid = grid[np.maximum.accumulate(filled, axis=0), np.arange(n)][1:]  # forward fill down each column
        self.latest = grid[-1].copy()
        keep = max(1, max_cells // max(n, 1))
        if len(times) > keep:
            pick = np.unique(np.r_[np.linspace(0, len(times) - 1, keep).round().astype(int), len(times) - 1])
            times, frame_wall, grid = times[pick], frame_wall[pick], grid[pick]
        return times, frame_wall, grid


