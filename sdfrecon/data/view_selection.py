"""View selection: which of a dataset's views train and which evaluate (:func:`select_views`). The
evaluation views are fixed by the dataset alone, so runs with different ``n_views`` evaluate on the
same views and never train on them.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from sdfrecon.config.errors import ConfigError


def _evenly_spaced(items: Sequence[int], k: int, offset: int = 0) -> list[int]:
    """Return ``k`` of ``items`` at evenly spaced positions (``offset`` < len/k shifts them)."""
    n = len(items)
    return [items[offset + (i * n) // k] for i in range(k)]


def select_views(n_total: int, n_views: int | str = "all", eval_views: int | Sequence[int] = 10,
                 seed: int = 0, field_prefix: str = "dataset") -> tuple[list[int], list[int]]:
    """Split view indices ``0 … n_total−1`` into ``(train, eval)`` lists, both sorted and disjoint.

    ``eval_views`` is a list of indices, or a count of views spread evenly over all of them; they
    are fixed by the dataset alone, so runs with different ``n_views`` evaluate on the same views
    and never train on them. ``n_views`` is ``"all"`` (every other view) or a count chosen evenly
    spaced among the rest; ``seed`` shifts that even spacing deterministically (seed 0 starts at the
    first remaining view).
    """
    f_n, f_e = f"{field_prefix}.n_views", f"{field_prefix}.eval_views"
    if isinstance(n_total, bool) or not isinstance(n_total, int) or n_total < 1:
        raise ConfigError(field_prefix, f"the dataset has no views (n_total={n_total!r})")
    if isinstance(eval_views, bool):
        raise ConfigError(f_e, f"expected a count or a list of view indices, got {eval_views!r}")
    if isinstance(eval_views, int):
        if not 0 <= eval_views < n_total:
            raise ConfigError(f_e, f"must be a count in [0, {n_total - 1}] (at least one view must "
                              f"remain for training), got {eval_views}")
        ev = _evenly_spaced(list(range(n_total)), eval_views) if eval_views else []
    else:
        try:
            ev = [int(i) for i in eval_views]
            ok = all(not isinstance(i, bool) and int(i) == i for i in eval_views)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ConfigError(f_e, f"expected a count or a list of view indices, got {eval_views!r}")
        bad = [i for i in ev if not 0 <= i < n_total]
        if bad:
            raise ConfigError(f_e, f"view indices {bad} out of range 0..{n_total - 1}")
        if len(set(ev)) != len(ev):
            raise ConfigError(f_e, f"duplicate view indices in {ev}")
        if len(ev) >= n_total:
            raise ConfigError(f_e, "every view is an evaluation view; none is left for training")
    ev_set = set(ev)
    rest = [i for i in range(n_total) if i not in ev_set]
    if isinstance(n_views, str):
        if n_views != "all":
            raise ConfigError(f_n, f"expected a positive integer or 'all', got {n_views!r}")
        return rest, sorted(ev)
    if isinstance(n_views, bool) or not isinstance(n_views, (int, np.integer)):
        raise ConfigError(f_n, f"expected a positive integer or 'all', got {n_views!r}")
    k = int(n_views)
    if k < 1:
        raise ConfigError(f_n, f"must be at least 1, got {k}")
    if k > len(rest):
        raise ConfigError(f_n, f"asks for {k} training views but only {len(rest)} remain "
                          f"({n_total} views, {len(ev)} for evaluation)")
    offset = int(seed) % max(len(rest) // k, 1)
    return _evenly_spaced(rest, k, offset), sorted(ev)
