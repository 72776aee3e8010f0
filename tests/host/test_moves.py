"""The moves file reader (dipcal.moves): sample times from FIFO drains (the ODR fitted against
the board's clock), units, truncated and broken moves dropped with a note, refusals naming the
file and line with the fix."""

import os

import numpy as np
import pytest

from dipcal import moves
from dipcal.errors import DipcalError
from dipcal.solver import gyro_poses as gp


def _sim(seed=1, odr_error=0.004):
    rng = np.random.default_rng(seed)
    return gp.simulate_session(rng, np.eye(3), np.zeros(3), odr_error=odr_error)


def _write(tmp_path, S, name="s.csv", **kw):
    path = tmp_path / moves.logfile.moves_path(name)
    path.write_text(moves.text(S["moves_t_ms"], S["moves_k"], S["moves_y"], log_name=name, **kw))
    return str(path)


def test_fifo_times_fit_the_true_odr_and_space_the_samples_by_it(tmp_path):
    S = _sim()
    mv = moves.read(_write(tmp_path, S), "s.csv")
    true_odr = 119.0 * 1.004
    assert abs(mv.odr_fit_hz / true_odr - 1) < 2e-4
    assert any("ODR fitted from" in n and ("%.4f Hz" % mv.odr_fit_hz) in n for n in mv.notes)
    # times within a sample of the truth (one constant offset aside), spacing the fitted ODR
    d = mv.t_s - S["sample_t_s"]
    assert np.ptp(d - np.median(d)) < 1.0 / true_odr
    k = mv.move == 3
    assert np.allclose(np.diff(mv.t_s[k]), 1.0 / mv.odr_fit_hz)
    assert np.allclose(mv.y, S["moves_y"], atol=1e-5) and mv.unit == "dps" and mv.source == "fifo"


def test_counts_become_dps_and_poll_times_are_the_steps(tmp_path):
    S = _sim()
    S["moves_y"] = np.round(S["moves_y"] / 0.00875)
    mv = moves.read(_write(tmp_path, S, unit="counts", sensitivity_dps=0.00875, source="poll"), "s.csv")
    assert mv.unit == "dps" and np.allclose(mv.y, S["moves_y"] * 0.00875)
    assert np.allclose(mv.t_s, S["moves_t_ms"] * 1e-3) and mv.odr_fit_hz is None


def test_a_truncated_move_and_a_broken_line_are_dropped_with_a_note(tmp_path):
    S = _sim()
    path = _write(tmp_path, S, truncated=(4,))
    lines = open(path).read().splitlines(True)
    i = next(k for k, ln in enumerate(lines) if ln.startswith(tuple("0123456789")) and ln.split(",")[1] == "7")
    lines[i] = lines[i].split(",")[0] + ",7,0.1,x,0.2\n"
    open(path, "w").write("".join(lines))
    mv = moves.read(path, "s.csv")
    assert set(mv.dropped) == {4, 7} and 4 not in mv.moves() and 7 not in mv.moves() and 5 in mv.moves()
    assert any("move 4 dropped: truncated" in n for n in mv.notes)
    assert any(("move 7 dropped: %s:%d: a field is not a finite number" % (path, i + 1)) in n for n in mv.notes)


def test_find_by_the_header_line_or_beside_the_log(tmp_path):
    S = _sim()
    log = tmp_path / "s.csv"
    log.write_text("# dipcal-log 1\n")
    assert moves.find(str(log), {}) is None
    path = _write(tmp_path, S)
    assert moves.find(str(log), {}) == path
    assert moves.find(str(log), {"moves": "dipcal_log_moves.csv"}) == path     # the board's name: saved as s_moves
    os.rename(path, str(tmp_path / "dipcal_log_moves.csv"))
    assert moves.find(str(log), {"moves": "dipcal_log_moves.csv"}) == str(tmp_path / "dipcal_log_moves.csv")
    assert moves.find(str(log), {"moves": "other.csv"}) is None
    assert "names its moves file other.csv in its header, but neither that nor s_moves.csv" in moves.missing_text(
        str(log), {"moves": "other.csv"})


@pytest.mark.parametrize("edit,match", [
    (lambda t: t.replace("# dipcal-moves 1\n", ""), r":\d+: not a dipcal moves file"),
    (lambda t: t.replace("# dipcal-moves 1", "# dipcal-moves 2"), r":1: moves format version 2; this dipcal reads "
                                                                    r"version 1 \(upgrade dipcal\)"),
    (lambda t: t.replace("# gyro_unit: dps\n", ""), r"no '# gyro_unit:' line"),
    (lambda t: t.replace("gyro_unit: dps", "gyro_unit: mdps"), r":3: gyro_unit 'mdps' is not one of"),
    (lambda t: t.replace("gyro_unit: dps", "gyro_unit: counts"), r"gyro_sensitivity_dps is None; add"),
    (lambda t: t.replace("gyro_odr_hz: 119", "gyro_odr_hz: fast"), r":4: gyro_odr_hz is 'fast'"),
    (lambda t: t.replace("gyro_source: fifo", "gyro_source: dma"), r":5: gyro_source is 'dma'"),
    (lambda t: t.replace("t_ms,move,gx,gy,gz", "t_ms,gx,gy,gz,move"), r":7: header is t_ms,gx,gy,gz,move"),
    (lambda t: t.replace("# log: s.csv", "# log: s.csv\n# session: 1234abcd"), r":3: is session 1234abcd's, but "
                                                                              r"s.csv is session 99999999's"),
    (lambda t: t.replace("gyro_odr_hz: 119", "gyro_odr_hz: 100"), r"ODR of 119(\.\d+)? Hz, not the 100 Hz"),
])
def test_bad_files_are_refused_with_the_line_and_the_fix(tmp_path, edit, match):
    S = _sim(odr_error=0.0)
    path = _write(tmp_path, S)
    with open(path) as fh:
        new = edit(fh.read())
    with open(path, "w") as fh:
        fh.write(new)
    with pytest.raises(DipcalError, match=match):
        moves.read(path, "s.csv", "99999999")
