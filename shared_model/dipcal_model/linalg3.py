"""Small 3-vector and 3x3-matrix helpers on plain lists (rows), for boards without numpy.

Example::

    from dipcal_model.linalg3 import inv3, mat_vec
    mat_vec(inv3([[2, 0, 0], [0, 2, 0], [0, 0, 2]]), [1, 2, 3])  # [0.5, 1.0, 1.5]
"""

import math


def det3(M):
    """Determinant of a 3x3 matrix given as rows."""
    return (M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1])
            - M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0])
            + M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0]))


def inv3(M):
    """Inverse of a 3x3 matrix (adjugate / determinant). Raises ValueError if singular."""
    d = det3(M)
    if d == 0.0:
        raise ValueError("matrix is singular")
    a, b, c = M[0]
    e, f, g = M[1]
    h, i, j = M[2]
    return [
        [(f * j - g * i) / d, (c * i - b * j) / d, (b * g - c * f) / d],
        [(g * h - e * j) / d, (a * j - c * h) / d, (c * e - a * g) / d],
        [(e * i - f * h) / d, (b * h - a * i) / d, (a * f - b * e) / d],
    ]


def matmul3(A, B):
    """Product of two 3x3 matrices."""
    return [[A[r][0] * B[0][c] + A[r][1] * B[1][c] + A[r][2] * B[2][c]
             for c in range(3)] for r in range(3)]


def transpose3(A):
    return [[A[c][r] for c in range(3)] for r in range(3)]


def mat_vec(M, v):
    """M v for a 3x3 matrix and a 3-vector."""
    return [M[r][0] * v[0] + M[r][1] * v[1] + M[r][2] * v[2] for r in range(3)]


def dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def cross(u, v):
    return [u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0]]


def norm(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def unit(v):
    """v / |v| as a tuple; ValueError for a zero vector."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n == 0.0:
        raise ValueError("zero vector has no direction")
    return (v[0] / n, v[1] / n, v[2] / n)


def angle_deg(u, v):
    """Angle between two unit vectors, degrees (clamped: robust near 0 and 180)."""
    d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    if d > 1.0:
        d = 1.0
    elif d < -1.0:
        d = -1.0
    return math.degrees(math.acos(d))


def frobenius(M):
    return math.sqrt(sum(M[r][c] * M[r][c] for r in range(3) for c in range(3)))


def orthonormality_error(M):
    """Largest absolute entry of M M^T - I."""
    P = matmul3(M, transpose3(M))
    return max(abs(P[r][c] - (1.0 if r == c else 0.0)) for r in range(3) for c in range(3))


def rotation_angle_deg(M):
    """Rotation angle of a proper rotation matrix (principal angle), in degrees."""
    c = (M[0][0] + M[1][1] + M[2][2] - 1.0) / 2.0
    if c > 1.0:
        c = 1.0
    elif c < -1.0:
        c = -1.0
    return math.degrees(math.acos(c))
