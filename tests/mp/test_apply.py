"""On-device apply: Calibrator from flash gives the shared model's numbers (portable)."""

import gc

from _mptest import assert_close, check, raises, tmpdir
from _calfixtures import GYRO_H, GYRO_T, example_cal, gyro_cal
from dipcal_device import store
from dipcal_device.apply import Calibrator
from dipcal_model import model, calfile

SAMPLES = [((0.02, -0.01, 1.03), (0.32, -0.1, -0.35)), ((1.01, 0.03, 0.05), (0.1, 0.2, -0.4)),
           ((-0.3, 0.7, -0.6), (-0.2, -0.3, 0.1))]


def test_calibrator_matches_shared_model():
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, example_cal())
    c = Calibrator.load(p)
    ref = model.Model(calfile.validate(example_cal()))
    for ya, ym in SAMPLES:
        f, b = c.apply(ya, ym)
        rf, rb = ref.apply(ya, ym)
        assert_close(list(f), list(rf), 1e-7)
        assert_close(list(b), list(rb), 1e-7)
        assert_close(c.heading_deg(), ref.heading_deg(), 1e-6)
        assert_close(c.dip_deg(), ref.dip_deg(), 1e-6)


def test_apply_reuses_its_buffers():
    c = Calibrator(calfile.validate(example_cal()))
    f1, b1 = c.apply(*SAMPLES[0])
    f2, b2 = c.apply(*SAMPLES[1])
    check(f1 is f2 and b1 is b2, "apply must fill the same preallocated buffers")


def _float_bytes():
    """Heap bytes one float result costs on this port (a GC block: 16 B on 32-bit, 32 B on 64-bit)."""
    x = 1.25
    gc.collect()
    a0 = gc.mem_alloc()
    y = x * 3.0
    y = y * 3.0
    y = y * 3.0
    y = y * 3.0
    return (gc.mem_alloc() - a0) / 4


def _heap_per_call(fn, *args):
    """(heap bytes one fn(*args) allocates, bytes of one float), averaged over 20 calls after a
    first; None under CPython (no heap counter: the MicroPython run checks this)."""
    fn(*args)
    if not hasattr(gc, "mem_alloc"):
        return None
    per_float = _float_bytes()
    gc.collect()
    gc.disable()
    a0 = gc.mem_alloc()
    for _ in range(20):
        fn(*args)
    per = (gc.mem_alloc() - a0) / 20
    gc.enable()
    return per, per_float


def test_apply_heap_per_sample_is_only_float_results():
    # Pure path: 3 rows x (3 products + 3 sums) floats per sensor = 36 float results,
    # nothing else (no lists, tuples or bound methods).
    c = Calibrator(calfile.validate(example_cal()))
    m = _heap_per_call(c.apply, *SAMPLES[0])
    if m is None:
        return
    per, per_float = m
    check(not per > 36 * per_float,   # tests/host/test_docs.py reads the 36 from this line
          "apply allocates %d bytes per sample, more than 36 floats of %d bytes", per, per_float)


def test_batch_without_ulab_says_so():
    c = Calibrator(calfile.validate(example_cal()))
    if c.has_ulab():
        return  # the ulab tests cover this firmware
    e = raises(ValueError, c.apply_batch, [SAMPLES[0][0]], [SAMPLES[0][1]])
    check("needs ulab" in str(e), "%s", e)


# --- issue 15: the calibrated angular rate ---------------------------------------------

RATES_DPS = ((0.0, 0.0, 0.0), (30.0, -12.5, 4.0), (-180.0, 95.0, 200.0), (0.5, 0.25, -0.125))


def _forward(w):
    """Raw gyro reading of the rate w (accel axes): y_g = T_g w + h_g, the model run forwards."""
    return [GYRO_T[r][0] * w[0] + GYRO_T[r][1] * w[1] + GYRO_T[r][2] * w[2] + GYRO_H[r] for r in range(3)]


def test_rate_inverts_the_gyro_model():
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, gyro_cal())                 # through the board copy, as dipcal push leaves it
    c = Calibrator.load(p)
    check(c.has_gyro() and c.gyro_unit == "dps", "gyro entry lost on the board: %r" % c.gyro_unit)
    for w in RATES_DPS:
        got = c.rate(_forward(w))
        # float32 buffer: 1e-6 relative of the largest raw value (~200 dps)
        assert_close(list(got), list(w), 2e-4, "rate of %r" % (w,))
    check(c.rate(GYRO_H) is c.w, "rate must fill the preallocated buffer")
    assert_close(list(c.w), [0.0, 0.0, 0.0], 1e-6, "the bias reads as zero rate")


def test_rate_without_gyro_says_so():
    c = Calibrator(calfile.validate(example_cal()))
    check(not c.has_gyro(), "no gyro in the fixture")
    e = raises(ValueError, c.rate, (0.0, 0.0, 0.0))
    check("no gyro entry" in str(e), str(e))


def test_rate_heap_per_sample_is_only_float_results():
    # 3 rows x (3 products + 3 sums) = 18 float results, nothing else
    c = Calibrator(calfile.validate(gyro_cal()))
    m = _heap_per_call(c.rate, _forward(RATES_DPS[1]))
    if m is None:
        return
    per, per_float = m
    check(per <= 18 * per_float, "rate allocates %d bytes per sample, more than 18 floats of %d bytes"
          % (per, per_float))
    check(per_float == 0 or per > 0, "the heap counter saw nothing: the check measured nothing")


def test_rate_batch_without_ulab_says_so():
    c = Calibrator(calfile.validate(gyro_cal()))
    if c.has_ulab():
        return  # the ulab tests cover this firmware
    e = raises(ValueError, c.rate_batch, [[0.0, 0.0, 0.0]])
    check("needs ulab" in str(e), str(e))
