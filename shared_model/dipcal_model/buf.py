"""Preallocated float buffers for the sampling loops.

``zeros(n)`` makes an ``array('f')`` of n zeros in one heap block.  The array
constructor reads the length of ``range(n)`` first and allocates exactly n floats;
``array('f', bytearray(4 * n))`` would need a second block of the same size at the
same moment (the bytearray), and ``[0.0] * n`` a list of n pointers: both fragment a
small heap, where a 1,800-byte ring buffer must find one free run.

Example::

    from dipcal_model.buf import zeros
    ring = zeros(50 * 9)
"""

from array import array


def zeros(n):
    """array('f') of n zeros, allocated once, without a temporary of its size."""
    a = array("f", range(n))
    for i in range(n):
        a[i] = 0.0
    return a
