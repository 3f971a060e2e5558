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
# A 128-byte TX buffer holds five SAMPLE frames (22 bytes each) between loop passes.
CPPFLAGS += -DSERIAL_TX_BUFFER_SIZE=128

include /usr/share/arduino/Arduino.mk
