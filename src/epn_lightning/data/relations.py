"""The target's relation to the ego at time t, from lane ids and longitudinal positions.

follower: the ego is directly ahead of the target in the target's lane (no vehicle between);
leader: the ego is directly behind it; side: the target is in a lane next to the ego's; other:
anything else (e.g. the same lane with a vehicle between them).
"""

import numpy as np

RELATION_NAMES: tuple[str, ...] = ("follower", "leader", "side", "other")
FOLLOWER, LEADER, SIDE, OTHER = range(len(RELATION_NAMES))


def nearest_per_row(centre: np.ndarray, other: np.ndarray, distance: np.ndarray, n_rows: int) -> np.ndarray:
    """(n_rows,) int64: for each centre row the `other` row at the smallest `distance`, -1 if none."""
    nearest = np.full(n_rows, -1, dtype=np.int64)
    if centre.shape[0] == 0:
        return nearest
    order = np.lexsort((distance, centre))
    c = centre[order]
    first = np.ones(c.shape[0], dtype=bool)
    first[1:] = c[1:] != c[:-1]
    nearest[c[first]] = other[order][first]
    return nearest


def ego_relations(
    ego: np.ndarray,
    target: np.ndarray,
    centre: np.ndarray,
    other: np.ndarray,
    pos: np.ndarray,
    lane: np.ndarray,
) -> np.ndarray:
    """(S,) int8 relation (RELATION_NAMES index) of each sample's target row to its ego row.

    `centre`, `other` (P,): every pair of rows at the same time near each other (both orders),
    among all vehicles, so "directly" ahead / behind sees vehicles that are no sample's target.
    pos (R, 2) [x, y], lane (R,).
    """
    n_rows = pos.shape[0]
    dy = pos[other, 1] - pos[centre, 1]  # (P,)
    same = lane[other] == lane[centre]  # (P,)
    ahead, behind = same & (dy > 0), same & (dy < 0)
    nearest_ahead = nearest_per_row(centre[ahead], other[ahead], dy[ahead], n_rows)  # (R,)
    nearest_behind = nearest_per_row(centre[behind], other[behind], -dy[behind], n_rows)  # (R,)
    relation = np.full(ego.shape[0], OTHER, dtype=np.int8)
    relation[np.abs(lane[target].astype(np.int64) - lane[ego]) == 1] = SIDE
    relation[nearest_ahead[ego] == target] = LEADER
    relation[nearest_behind[ego] == target] = FOLLOWER
    return relation
