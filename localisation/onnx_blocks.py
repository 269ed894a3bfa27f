"""The node blocks of :mod:`localisation.onnx_graphs`: trees, AdaBoost medians, perceptrons.

Each block reads the features ``x`` (N, n_in) float64 in millimetres and returns the name of
an (N, n_out) float64 tensor, its contribution to G in millimetres.
"""

from __future__ import annotations

import numpy as np

I64 = np.int64
FLOAT, DOUBLE, INT32 = 1, 11, 6  # onnx.TensorProto's element types


def tree_block(g, x: str, trees: list, n_out: int) -> str:
    """Every tree as one tree of a single ``TreeEnsembleRegressor`` (SUM, leaf values scaled),
    the features compared in float32 as scikit-learn's trees compare them."""
    a: dict[str, list] = {
        k: []
        for k in (
            "nodes_treeids",
            "nodes_nodeids",
            "nodes_featureids",
            "nodes_values",
            "nodes_modes",
            "nodes_truenodeids",
            "nodes_falsenodeids",
            "target_treeids",
            "target_nodeids",
            "target_ids",
            "target_weights",
        )
    }
    for tid, (tree, columns, target, scale) in enumerate(trees):
        leaf = tree.children_left == -1
        ids = np.arange(tree.node_count)
        a["nodes_treeids"] += [tid] * tree.node_count
        a["nodes_nodeids"] += ids.tolist()
        a["nodes_featureids"] += np.where(
            leaf, 0, columns[np.where(leaf, 0, tree.feature)]
        ).tolist()
        a["nodes_values"] += np.where(leaf, 0.0, float32_at_most(tree.threshold)).tolist()
        a["nodes_modes"] += np.where(leaf, "LEAF", "BRANCH_LEQ").tolist()
        a["nodes_truenodeids"] += np.where(leaf, 0, tree.children_left).tolist()
        a["nodes_falsenodeids"] += np.where(leaf, 0, tree.children_right).tolist()
        leaves = ids[leaf]
        a["target_treeids"] += [tid] * len(leaves)
        a["target_nodeids"] += leaves.tolist()
        a["target_ids"] += [int(target)] * len(leaves)
        a["target_weights"] += (scale * tree.value[leaves, 0, 0]).tolist()
    x32 = g.op("Cast", x, to=FLOAT)
    y = g.op(
        "TreeEnsembleRegressor",
        x32,
        n_targets=n_out,
        aggregate_function="SUM",
        post_transform="NONE",
        **a,
    )
    return g.op("Cast", y, to=DOUBLE)


def float32_at_most(threshold: np.ndarray) -> np.ndarray:
    """The largest float32 ≤ each float64 threshold: for a float32 x, ``x <= t`` exactly when
    ``x <= float32_at_most(t)`` (rounding to nearest would flip x == float32(t) > t)."""
    t32 = np.asarray(threshold).astype(np.float32)
    up = t32.astype(np.float64) > threshold
    t32[up] = np.nextafter(t32[up], np.float32(-np.inf))
    return t32.astype(np.float64)


def median_block(g, x: str, medians: list, n_out: int) -> list[str]:
    """AdaBoost's weighted median, as scikit-learn's ``_get_median_predict`` takes it: the
    members' predictions sorted, their weights summed in that order (float64), the first one
    whose cumulative weight reaches half the total. All terms share one block of nodes, the
    ones with fewer members (boosting stopped early) padded with members that predict +inf
    with weight 0: sorted last, they change neither the sums nor the median."""
    if not medians:
        return []
    t, m = len(medians), max(len(i) for _, i, *_ in medians)
    n_in = medians[0][0].shape[1]
    coefs, intercepts, weights = np.zeros((t, m, n_in)), np.full((t, m), np.inf), np.zeros((t, m))
    place = np.zeros((t, n_out))
    for row, (c, i, w, target, scale) in enumerate(medians):
        coefs[row, : len(i)], intercepts[row, : len(i)], weights[row, : len(i)] = c, i, w
        place[row, target] = scale
    p = g.op("MatMul", x, g.const(coefs.reshape(t * m, n_in).T))
    p = g.op("Reshape", g.op("Add", p, g.const(intercepts.ravel())), g.const([-1, t, m], I64))
    values, order = g.op("TopK", p, g.const([m], I64), n_out=2, axis=-1, largest=0, sorted=1)
    flat = g.op("Add", order, g.const(np.arange(t)[:, None] * m, I64))  # into weights.ravel()
    cdf = g.op("CumSum", g.op("Gather", g.const(weights.ravel()), flat), g.const(2, I64))
    total = g.op("Slice", cdf, g.const([-1], I64), g.const([m], I64), g.const([2], I64))
    above = g.op("GreaterOrEqual", cdf, g.op("Mul", total, g.const(0.5)))
    first = g.op("ArgMax", g.op("Cast", above, to=INT32), axis=2, keepdims=1)
    median = g.op("GatherElements", values, first, axis=2)
    median = g.op("Reshape", median, g.const([-1, t], I64))
    return [g.op("MatMul", median, g.const(place))]


ACTIVATIONS = {"relu": "Relu", "tanh": "Tanh", "logistic": "Sigmoid", "identity": None}


def mlp_block(g, x: str, mlps: list, n_in: int, n_out: int) -> list[str]:
    """Perceptrons of the same depth and activation side by side: block-diagonal layers, the
    output layer's columns the terms' targets (scaled)."""
    groups: dict[tuple, list] = {}
    for term in mlps:
        mlp = term[0]
        if mlp.out_activation_ != "identity" or mlp.activation not in ACTIVATIONS:
            raise NotImplementedError(f"MLP with {mlp.activation}/{mlp.out_activation_}")
        groups.setdefault((len(mlp.coefs_), mlp.activation), []).append(term)
    out = []
    for (depth, activation), group in groups.items():
        h, n_rows, prev = x, n_in, None
        for layer in range(depth):
            last = layer == depth - 1
            widths = [mlp.coefs_[layer].shape[1] for mlp, *_ in group]
            starts = np.concatenate([[0], np.cumsum(widths)])
            W = np.zeros((n_rows, n_out if last else starts[-1]))
            b = np.zeros(W.shape[1])
            for k, (mlp, columns, target, scale) in enumerate(group):
                w, c = mlp.coefs_[layer], mlp.intercepts_[layer]
                rows = columns if layer == 0 else np.arange(prev[k], prev[k + 1])
                if last:
                    np.add.at(W, (rows, target), scale * w[:, 0])
                    b[target] += scale * c[0]
                else:
                    np.add.at(W, (rows, slice(starts[k], starts[k + 1])), w)
                    b[starts[k] : starts[k + 1]] = c
            h = g.op("Add", g.op("MatMul", h, g.const(W)), g.const(b))
            if not last and ACTIVATIONS[activation]:
                h = g.op(ACTIVATIONS[activation], h)
            prev, n_rows = starts, W.shape[1]
        out.append(h)
    return out
