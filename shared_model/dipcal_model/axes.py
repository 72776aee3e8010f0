"""The axis relation between the accelerometer die and the magnetometer die.

This is the one place where a sensor's known axis map lives; nothing else in
dipcal flips signs.  A map ``P`` is a signed permutation matrix (rows) taking a
vector in magnetometer axes to the same vector in accelerometer axes::

    v_accel = P v_mag

LSM9DS1 (datasheet, Figure 1 "Pin connections"): the magnetometer's X axis
points opposite to the accelerometer/gyro X axis, Y and Z agree.  That is a
reflection (det P = -1): no rotation can represent it, so a calibration keeps it
inside ``mag.T`` (det < 0).

NANO33-REV2 (Arduino Nano 33 BLE Sense Rev2: BMI270 accel/gyro, BMM150 mag, two chips
on one board): the same axes, a rotation (det P = +1).  Both Bosch datasheets draw
right-handed sensing axes (BMI270 section 8.2, BMM150 "sensing axes orientation"), so
no reflection can relate them; the Arduino_BMI270_BMM150 library reports the BMM150 in
its own axes, and its BMI270 remap (-y, -x, z) on the Nano 33 BLE is the Rev1 one that
its issue #44 / pull request #68 find wrong for Rev2, whose BMI270 axes are the board's
printed ones.  docs/conventions.md gives the sources; the fit checks the map against
the data and warns when they differ.

Example::

    from dipcal_model.axes import axis_map, map_vector
    P = axis_map("LSM9DS1")
    map_vector(P, (0.2, 0.1, -0.4))   # [-0.2, 0.1, -0.4]
"""

from dipcal_model.linalg3 import mat_vec

# Sensor name (upper case) -> signed permutation, rows, mag axes -> accel axes.
AXIS_MAPS = {
    "LSM9DS1": ((-1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "NANO33-REV2": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    # Identity for sensors where both dies share axes (or the user already mapped them).
    "IDENTITY": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
}


def axis_map(sensor):
    """Signed permutation for a sensor name, or raise ValueError naming the known ones."""
    key = str(sensor).strip().upper()
    if key not in AXIS_MAPS:
        raise ValueError("unknown sensor %r: known axis maps are %s; or give none and let the fit detect it"
                         % (sensor, ", ".join(sorted(AXIS_MAPS))))
    return AXIS_MAPS[key]


# P v for a signed permutation P (the one matrix-vector product, in linalg3).
map_vector = mat_vec
