"""In-frame consolidation: transitive groups of candidates whose centroids are within a radius."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pipeline.detect.types import Cluster, Removal


def consolidation_groups(clusters: Sequence[Cluster], radius_m: float) -> list[list[int]]:
    """Groups (lists of indices, ascending) of clusters linked by chains of centroid distances
    <= ``radius_m``; groups ordered by their smallest index."""
    n = len(clusters)
    if n == 0:
        return []
    xy = np.array([[c.x, c.y] for c in clusters], dtype=np.float64)
    d2 = ((xy[:, None, :] - xy[None, :, :]) ** 2).sum(axis=2)
    adj = d2 <= radius_m * radius_m * (1.0 + 1e-12)
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for i, j in zip(*np.nonzero(np.triu(adj, k=1)), strict=True):
        ri, rj = find(int(i)), find(int(j))
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return sorted(groups.values(), key=lambda g: g[0])


def consolidate(
    clusters: Sequence[Cluster], radius_m: float, indices: Sequence[int] | None = None
) -> tuple[list[int], list[Removal]]:
    """Keep one representative per group: most points, then largest extent, then lowest index.

    ``indices`` are the labels used in the removal reasons (default 0..n-1), e.g. positions in
    `DetectionResult.candidates`. Returns the kept positions (into ``clusters``, ascending) and
    the removals ("consolidated into <index of the representative>").
    """
    idx = list(range(len(clusters))) if indices is None else list(indices)
    kept: list[int] = []
    removed: list[Removal] = []
    for group in consolidation_groups(clusters, radius_m):
        rep = max(group, key=lambda i: (clusters[i].n_points, clusters[i].extent_m, -i))
        kept.append(rep)
        for i in group:
            if i != rep:
                removed.append(Removal(clusters[i], "consolidate", f"consolidated into {idx[rep]}"))
    kept.sort()
    return kept, removed
