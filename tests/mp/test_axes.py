"""The named axis relation between the LSM9DS1 dies (portable)."""

from _mptest import check, raises
from dipcal_model import axes
from dipcal_model.linalg3 import det3


def is_signed_permutation(P):
    """True if P (3 rows of 3) has exactly one +-1 per row and column and zeros elsewhere."""
    if len(P) != 3:
        return False
    cols = [0, 0, 0]
    for row in P:
        if len(row) != 3:
            return False
        nz = 0
        for c in range(3):
            v = row[c]
            if v == 0:
                continue
            if v != 1 and v != -1:
                return False
            nz += 1
            cols[c] += 1
        if nz != 1:
            return False
    return cols == [1, 1, 1]


def test_lsm9ds1_magnetometer_x_is_reversed():
    P = axes.axis_map("LSM9DS1")
    check(axes.map_vector(P, (0.2, 0.1, -0.4)) == [-0.2, 0.1, -0.4], "LSM9DS1 map must reverse X only")
    check(det3(P) == -1, "the LSM9DS1 map is a reflection")
    check(axes.axis_map("lsm9ds1") is P, "names are case-insensitive")


def test_every_map_is_a_signed_permutation():
    for name in axes.AXIS_MAPS:
        P = axes.AXIS_MAPS[name]
        check(is_signed_permutation(P), name)
        # A signed permutation is its own inverse-transpose: P P^T = I.
        for r in range(3):
            for c in range(3):
                s = sum(P[r][k] * P[c][k] for k in range(3))
                check(s == (1 if r == c else 0), name)


def test_is_signed_permutation_rejects():
    for bad in (((1, 0, 0), (1, 0, 0), (0, 0, 1)), ((2, 0, 0), (0, 1, 0), (0, 0, 1)),
                ((1, 0, 0), (0, 1, 0)), ((1, 1, 0), (0, 0, 0), (0, 0, 1))):
        check(not is_signed_permutation(bad), "%r", bad)


def test_unknown_sensor_names_known_ones():
    e = raises(ValueError, axes.axis_map, "MPU9250")
    check("LSM9DS1" in str(e) and "MPU9250" in str(e), "%s", e)
