"""toolbox.sos.basis: the fast unique rows are numpy's, whatever the rows' width."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.sos.basis import sign_symmetry_blocks, unique_rows


@pytest.mark.parametrize(
    ("shape", "high"),
    [((300, 53), 2), ((200, 8), 5), ((400, 70), 3), ((50, 3), 1000), ((40, 200), 2), ((5, 1), 1)],
)
def test_unique_rows_are_numpys_on_narrow_and_wide_rows(shape, high):
    """One radix code where the columns fit in 62 bits, several where they do not (the parity
    rows of a 47 × 47 matrix constraint): the same sorted rows and inverse as np.unique."""
    rows = np.random.default_rng(shape[0]).integers(0, high + 1, size=shape)
    rows = np.vstack([rows, rows[::3]])  # repeats
    uniq, inverse = unique_rows(rows)
    want, want_inverse = np.unique(rows, axis=0, return_inverse=True)
    assert np.array_equal(uniq, want) and np.array_equal(inverse, want_inverse.ravel())


def test_a_constant_matrix_splits_into_its_connected_blocks():
    """A constant 60 × 60 matrix constraint with two coupled groups of entries: two blocks."""
    n, eye = 60, np.eye(60, dtype=np.int64)
    pairs = [(i, i + 1) for i in range(29)] + [(i, i + 1) for i in range(30, 59)]
    pairs += [(i, i) for i in range(n)]
    points = np.array([eye[i] + eye[j] for i, j in pairs])
    blocks = sign_symmetry_blocks(points, eye)
    assert sorted(map(len, blocks)) == [30, 30]
    assert {tuple(b) for b in blocks} == {tuple(range(30)), tuple(range(30, 60))}
