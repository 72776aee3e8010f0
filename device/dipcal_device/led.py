"""The logger's status LED (imported only when a session is given one).

Example (MicroPython)::

    from dipcal_device.led import Led
    led = Led(25)            # a pin number, a machine.Pin or a digitalio.DigitalInOut
    led.set(True)
"""


class Led:
    """Status LED on a machine.Pin (value(v)), a digitalio.DigitalInOut (.value = v), or a
    pin number (MicroPython).  ``active_low`` for LEDs wired to 3V3."""

    def __init__(self, pin, active_low=False):
        if isinstance(pin, int):
            import machine
            pin = machine.Pin(pin, machine.Pin.OUT)
        self.pin = pin
        self.active_low = active_low
        self._call = callable(getattr(pin, "value", None))
        self.state = None

    def set(self, on):
        on = bool(on)
        if on == self.state:
            return
        self.state = on
        v = on != self.active_low
        if self._call:
            self.pin.value(1 if v else 0)
        else:
            self.pin.value = v
