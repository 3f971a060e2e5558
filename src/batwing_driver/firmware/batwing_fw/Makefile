# Uno build of the batwing firmware with Debian's arduino-mk (see ../README.md, ../build.sh).
#   make            build build-uno/batwing_fw.{elf,hex}   (OBJDIR=... to build elsewhere)
#   make upload     flash a board on MONITOR_PORT (default /dev/ttyACM0)
BOARD_TAG = uno
TARGET = batwing_fw
ARDUINO_DIR = /usr/share/arduino
ARDMK_DIR = /usr/share/arduino
AVR_TOOLS_DIR = /usr
MONITOR_PORT ?= /dev/ttyACM0
MONITOR_BAUDRATE = 500000
# Debian's core 1.8.x expects a newer avr-gcc than Debian's 5.4 (shared note):
CXXFLAGS_STD = -std=gnu++11
CPPFLAGS += -DDECIMAL_DIG=17
# Extra defines for variants (e.g. BW_EXTRA_CPPFLAGS=-DBW_BAUD=1000000UL); empty by default.
CPPFLAGS += $(BW_EXTRA_CPPFLAGS)
include /usr/share/arduino/Arduino.mk
