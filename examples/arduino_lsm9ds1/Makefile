# Build with Debian's Arduino toolchain: apt-get install arduino-mk arduino-core-avr
#   make                      (an Arduino Uno; BOARD_TAG=nano etc. for others)
#   make upload MONITOR_PORT=/dev/ttyACM0
# Put dipcal_calibration.h here first: dipcal export calibration.json --to c -o dipcal_calibration.h
BOARD_TAG ?= uno
ARDUINO_LIBS = Wire
# Debian's arduino-core-avr 1.8.7 with its avr-gcc 5.4 lacks DECIMAL_DIG in WString.cpp.
CPPFLAGS += -DDECIMAL_DIG=17
include /usr/share/arduino/Arduino.mk
