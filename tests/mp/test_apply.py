"""On-device apply: Calibrator from flash gives the shared model's numbers (portable)."""

import gc

from _mptest import check, assert_close, raises, tmpdir
from _calfixtures import example_cal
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


def test_apply_heap_per_sample_is_only_float_results():
    # Pure path: 3 rows x (3 products + 3 sums) floats per sensor = 36 float results,
    # nothing else (no lists, tuples or bound methods).
    c = Calibrator(calfile.validate(example_cal()))
    ya, ym = SAMPLES[0]
    c.apply(ya, ym)
    if not hasattr(gc, "mem_alloc"):
        return  # CPython has no heap counter; the MicroPython run checks this
    per_float = _float_bytes()
    gc.collect()
    gc.disable()
    a0 = gc.mem_alloc()
    for _ in range(20):
        c.apply(ya, ym)
    per = (gc.mem_alloc() - a0) / 20
    gc.enable()
    check(not per > 36 * per_float,   # tests/host/test_docs.py reads the 36 from this line
          "apply allocates %d bytes per sample, more than 36 floats of %d bytes", per, per_float)


def test_batch_without_ulab_says_so():
    c = Calibrator(calfile.validate(example_cal()))
    if c.has_ulab():
        return  # the ulab tests cover this firmware
    e = raises(ValueError, c.apply_batch, [SAMPLES[0][0]], [SAMPLES[0][1]])
    check("needs ulab" in str(e), "%s", e)
