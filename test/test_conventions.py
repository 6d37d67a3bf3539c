"""The model conventions: the vectorised forms agree with the one-state functions."""

from __future__ import annotations

import math

import numpy as np

from cone_manipulator.core.conventions import Palm, flush_psi, flush_psis


def test_flush_psis_is_flush_psi_of_each_edge_on_its_palm():
    rng = np.random.default_rng(3)
    alpha = rng.uniform(-math.pi, math.pi, (4, 6))
    is_left = rng.random((4, 6)) < 0.5
    phi = rng.uniform(0.1, 3.0, (4, 1))
    psi = flush_psis(alpha, is_left, phi)
    assert psi.shape == (4, 6) and is_left.any() and not is_left.all()
    for i, j in np.ndindex(psi.shape):
        palm = Palm.LEFT if is_left[i, j] else Palm.RIGHT
        assert psi[i, j] == flush_psi(alpha[i, j], palm, phi[i, 0])
    assert flush_psis(0.3, False, 1.0) == flush_psi(0.3, Palm.RIGHT, 1.0)
    assert -math.pi < psi.min() and psi.max() <= math.pi
