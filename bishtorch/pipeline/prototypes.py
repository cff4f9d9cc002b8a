"""Prototype objects per category: k-medoids on the object-to-object BiSH_s distance (bish_spec.md 7.2).

The paper says prototypes are "selected by minimizing the intra-class BiSH_s distance, using k-means"; on a
distance matrix the workable reading is k-medoids, which is what the released code runs (with a time-seeded
random start). Here the start is seeded, so prototypes are reproducible.
"""

import numpy as np
import torch
from torch import Tensor

from bishtorch.checks import check_int_arg, check_tensor
from bishtorch.errors import InputError


def object_distance_matrix(view_dist: Tensor, object_of_image: Tensor, num_objects: int) -> Tensor:
    """Symmetrised object-to-object distance from an image-to-image distance matrix.

    ``dist(o1 -> o2) = sum over views t of o1 of min over views s of o2 of D(t, s)``;
    ``M[o1, o2] = min(dist(o1 -> o2), dist(o2 -> o1))`` (paper eq. 3), ``M[o, o] = 0``.

    Args:
        view_dist: ``[M, M]`` image distances ``D(t, s)`` between all images of one category (both cut with
            the dataset slab count).
        object_of_image: ``[M]`` object index of each image, in ``0..num_objects-1``.
        num_objects: number of objects ``O``.

    Returns:
        ``[O, O]`` float64 distances.
    """
    dims: dict = {}
    check_tensor("view_dist", view_dist, ("M", "M"), dims=dims)
    check_int_arg("num_objects", num_objects, 1)
    check_tensor("object_of_image", object_of_image, (dims["M"],), "int", low=0, high=num_objects - 1)
    M = view_dist.shape[0]
    obj = object_of_image.to(view_dist.device)
    big = torch.finfo(torch.float64).max
    d = view_dist.to(torch.float64)
    # min over the views of each target object: [M, O]
    per_obj = torch.full((M, num_objects), big, dtype=torch.float64, device=d.device)
    per_obj = per_obj.scatter_reduce(1, obj[None, :].expand(M, M), d, reduce="amin", include_self=True)
    # sum over the views of each source object: [O, O]
    directed = torch.zeros(num_objects, num_objects, dtype=torch.float64, device=d.device)
    directed.index_add_(0, obj, per_obj)
    sym = torch.minimum(directed, directed.T)
    sym.fill_diagonal_(0.0)
    return sym


def kmedoids(dist: Tensor | np.ndarray, k: int, seed: int = 0, max_iter: int = 100, patience: int = 5) -> list[int]:
    """k-medoids as in the released code, with a seeded start.

    Start from ``k`` distinct random objects; assign each object to the medoid with the smallest distance
    (ties: the first medoid); in each cluster choose the member with the smallest integer-truncated mean
    distance to all members, itself included (the current medoid is kept unless another is strictly better);
    stop after ``patience`` consecutive unchanged iterations or ``max_iter`` iterations.

    Args:
        dist: ``[O, O]`` symmetric object distances.
        k: number of medoids (clipped to ``O``).
        seed: seed of the random start.

    Returns:
        the medoid object indices, in cluster order.
    """
    d = check_tensor("dist", dist, ("O", "O")).detach().cpu().numpy().astype(np.float64)
    check_int_arg("k", k, 1)
    n = d.shape[0]
    if n == 0:
        raise InputError("kmedoids: dist: expected at least one object, got a [0, 0] matrix")
    if np.isnan(d).any():
        raise InputError("kmedoids: dist: NaN distances")
    k = min(k, n)
    rng = np.random.default_rng(seed)
    medoids = [int(i) for i in rng.choice(n, size=k, replace=False)]
    unchanged = 0
    for _ in range(max_iter):
        assign = np.argmin(d[:, medoids], axis=1)              # first medoid wins ties
        new = []
        for c, m in enumerate(medoids):
            members = [m] + [int(i) for i in np.flatnonzero(assign == c) if i != m]
            means = np.trunc(d[np.ix_(members, members)].mean(axis=1))
            best = members[int(np.argmin(means))]                # first (= current medoid) wins ties
            new.append(best)
        unchanged = unchanged + 1 if new == medoids else 0
        medoids = new
        if unchanged >= patience:
            break
    return medoids
