"""check(), the one way portable tests state what they expect, in this runtime.

tests/test_ports.py runs this module as .py and as mpy-cross -O3 bytecode too, where an
``assert`` statement is dropped: these tests pass there only if check still raises.
"""

from _mptest import check


def _failure(*args):
    """The AssertionError check(*args) raises, or None if it raised nothing."""
    try:
        check(*args)
    except AssertionError as e:
        return e
    return None


def test_a_false_condition_raises_with_the_message():
    e = _failure(False, "3 poses, want 12")
    if e is None:
        # not check() here: a check() that never raises would pass this test too
        raise RuntimeError("check(False, ...) raised nothing")
    check(str(e) == "3 poses, want 12", "message %r", str(e))
    for falsy in (0, 0.0, "", [], None):
        check(_failure(falsy, "x") is not None, "check(%r) passed", falsy)


def test_a_true_condition_returns_none():
    for truthy in (True, 1, "x", [0]):
        check(_failure(truthy, "never shown") is None, "check(%r) failed", truthy)
    check(check(1 == 1, "unused") is None, "check returns None")


def test_the_message_is_formatted_only_on_failure():
    check(str(_failure(False, "poses %d, reason %r", 3, "timeout")) == "poses 3, reason 'timeout'",
          "formatted message")
    # a passing check never formats: a wrong format string is no error until it fails
    check(True, "%d", "not a number")
    # without args a % in the message is literal
    check(str(_failure(False, "100% full")) == "100% full", "literal percent sign")
    # a non-string message (a tuple of values) is kept as the exception's argument
    e = _failure(False, (1, "two"))
    check(e is not None and e.args[0] == (1, "two"), "tuple message %r", e and e.args)


def test_the_default_message_says_a_check_failed():
    check(str(_failure(0)) == "check failed", "default %r", str(_failure(0)))
