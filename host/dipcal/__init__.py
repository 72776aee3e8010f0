"""dipcal: joint accelerometer + magnetometer calibration and axes alignment (host side).

After Papafotis & Sotiriadis, "Accelerometer and Magnetometer Joint Calibration and
Axes Alignment", Technologies 8(1):11, 2020.

Example::

    $ dipcal simulate -o poses.csv --truth truth.json
    $ dipcal fit poses.csv -o calibration.json --dip 54.6
    $ dipcal check-file calibration.json
"""

from dipcal_model import __version__  # noqa: F401  (the one version string)
