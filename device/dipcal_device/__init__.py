"""dipcal_device: the on-board half of dipcal (MicroPython and CircuitPython).

Load a calibration from flash and apply it in real time::

    from dipcal_device.apply import Calibrator
    cal = Calibrator.load("calibration.json")
    f, b = cal.apply(imu.accel(), imu.magnet())
    print(cal.heading_deg(), cal.dip_deg())
"""

from dipcal_model import __version__  # noqa: F401  (one version string, installed beside it)


def loaded(names):
    """Which of the module ``names`` are imported now (for ``unload``)."""
    import sys
    return [m for m in names if m in sys.modules]


def unload(names, had):
    """Forget the modules of ``names`` that were not in ``had``: code imported for one
    call (a calibration reader, the board file, appending) leaves no heap behind."""
    import sys
    for m in names:
        if m not in had and m in sys.modules:
            del sys.modules[m]
            i = m.rfind(".")
            try:  # the package keeps its submodule as an attribute too
                delattr(sys.modules[m[:i]], m[i + 1:])
            except Exception:  # a port that cannot delete it: the module just stays
                pass
