"""The fusion center's state as structures of arrays: the central tracks and the memory of
each sensor track's last fused state. A per-track column is declared in one place
(``COLUMNS``) and every keep, select and append goes through it."""

from __future__ import annotations

import numpy as np


class Tracks:
    """The central tracks, row ``k`` of every column for track ``id[k]``.

    x, C : the fused estimate (central frame) and its covariance.
    ax, aC : the *association filter* (association "gnn"): the same sensor tracks fused as
        if independent; associations are decided on it. Empty when not kept.
    id : the track's id; hits : its m/n history (bit ``k``: associated ``k`` slots ago);
    age : slots since it started; conf : confirmed; shared : ever fed by two radars at once
    (confirmed); fed : per radar, the last slot that radar fed it (-1: never).
    """

    COLUMNS = ("x", "C", "ax", "aC", "id", "hits", "age", "conf", "shared", "fed")

    def __init__(self, n_radars: int, association_filters: bool) -> None:
        self.assoc = association_filters
        self.x = np.zeros((0, 4))
        self.C = np.zeros((0, 4, 4))
        self.ax = np.zeros((0, 4))
        self.aC = np.zeros((0, 4, 4))
        self.id = np.zeros(0, dtype=np.int64)
        self.hits = np.zeros(0, dtype=np.uint64)
        self.age = np.zeros(0, dtype=np.int64)
        self.conf = np.zeros(0, dtype=bool)
        self.shared = np.zeros(0, dtype=bool)
        self.fed = np.full((0, n_radars), -1, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.x)

    def associating(self) -> tuple[np.ndarray, np.ndarray]:
        """The states and covariances sensor tracks are associated on: the association
        filters if kept, else the estimates."""
        return (self.ax, self.aC) if self.assoc else (self.x, self.C)

    def filters(self) -> tuple[np.ndarray, np.ndarray]:
        """The association filters, or no rows when they are not kept (the compiled
        kernels take an empty pair for "none")."""
        return (self.ax, self.aC) if self.assoc else (self.x[:0], self.C[:0])

    def append(self, x: np.ndarray, C: np.ndarray, ids: np.ndarray, fed: np.ndarray) -> None:
        """New tentative tracks ``(x, C)`` with ids ``ids`` and feeds ``fed``; their
        association filters start as their estimates."""
        n = len(ids)
        self.x = np.concatenate([self.x, x])
        self.C = np.concatenate([self.C, C])
        if self.assoc:
            self.ax = np.concatenate([self.ax, x])
            self.aC = np.concatenate([self.aC, C])
        self.id = np.concatenate([self.id, ids])
        self.hits = np.concatenate([self.hits, np.zeros(n, dtype=np.uint64)])
        self.age = np.concatenate([self.age, np.zeros(n, dtype=np.int64)])
        self.conf = np.concatenate([self.conf, np.zeros(n, dtype=bool)])
        self.shared = np.concatenate([self.shared, np.zeros(n, dtype=bool)])
        self.fed = np.concatenate([self.fed, fed])

    def keep(self, k: np.ndarray) -> None:
        """Keep the tracks ``k`` (a mask or indices), drop the rest."""
        for f in self.COLUMNS:
            if f in ("ax", "aC") and not self.assoc:
                continue
            setattr(self, f, getattr(self, f)[k])


class Memory:
    """What each sensor track last sent to a central track, sorted by its key
    ``radar_index << 32 | track id``.

    x, C : its state and covariance (central frame) at ``t``, as fused; central : the id of
    the central track it was fused into (-1: none); fused_t : when; var : its reported
    position variance (trace), as sent; strike : slots in a row it disagreed with another
    radar's track of its central track (the consistency check).
    """

    COLUMNS = ("key", "x", "C", "t", "central", "fused_t", "var", "strike")

    def __init__(self) -> None:
        self.key = np.zeros(0, dtype=np.int64)
        self.x = np.zeros((0, 4))
        self.C = np.zeros((0, 4, 4))
        self.t = np.zeros(0)
        self.central = np.zeros(0, dtype=np.int64)
        self.fused_t = np.zeros(0)
        self.var = np.zeros(0)
        self.strike = np.zeros(0, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.key)

    def keep(self, keep: np.ndarray) -> None:
        for f in self.COLUMNS:
            setattr(self, f, getattr(self, f)[keep])

    def forget(self, r: int) -> None:
        """Forget every memory of radar index ``r``."""
        self.keep((self.key >> 32) != r)

    def lookup(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each key's row and whether it is there."""
        idx = np.searchsorted(self.key, keys)
        found = idx < len(self.key)
        found[found] = self.key[idx[found]] == keys[found]
        return idx, found

    def store(self, keys, x, C, t, central, fused_t, var, strike=None, found_at=None) -> None:
        """Remember each sensor track's last fused state; ``found_at``: the :meth:`lookup`
        of ``keys``, when the memory has not changed since."""
        if strike is None:
            strike = np.zeros(len(keys), dtype=np.int64)
        idx, found = self.lookup(keys) if found_at is None else found_at
        if found.all():  # the common slot: every track is known
            self.x[idx], self.C[idx], self.t[idx] = x, C, t
            self.central[idx], self.fused_t[idx] = central, fused_t
            self.var[idx], self.strike[idx] = var, strike
            return
        if np.ndim(fused_t) == 0:
            fused_t = np.full(len(keys), fused_t)
        rows = dict(
            zip(
                self.COLUMNS,
                (keys, x, C, np.full(len(keys), t), central, fused_t, var, strike),
                strict=True,
            )
        )
        fi = idx[found]
        for f in self.COLUMNS[1:]:
            getattr(self, f)[fi] = rows[f][found]
        new = ~found
        if new.any():
            for f in self.COLUMNS:
                setattr(self, f, np.concatenate([getattr(self, f), rows[f][new]]))
            self.keep(np.argsort(self.key, kind="stable"))
