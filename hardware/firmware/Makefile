# The firmware for the Arduino Uno (ATmega328P, 16 MHz) with Debian's gcc-avr, avr-libc and
# arduino-core-avr, and the simavr harness that runs it (tests/test_simavr.py).
#   make -C hardware/firmware BUILD=/abs/build/dir     (the root Makefile's `make firmware`)
# Gives $(BUILD)/servo_receiver.{elf,hex}, $(BUILD)/sensor_streamer.{elf,hex},
# $(BUILD)/ankle-simavr.
BUILD ?= build
ARDUINO ?= /usr/share/arduino/hardware/arduino/avr
CORE := $(ARDUINO)/cores/arduino
VARIANT := $(ARDUINO)/variants/standard
MCU := atmega328p
F_CPU := 16000000L

CC := avr-gcc
CXX := avr-g++
FLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10819 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR \
	-Os -g -ffunction-sections -fdata-sections -flto -I$(CORE) -I$(VARIANT) \
	-I$(ARDUINO)/libraries/Wire/src
CFLAGS := $(FLAGS) -std=gnu11
CXXFLAGS := $(FLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -Wall -Wextra
LDFLAGS := -mmcu=$(MCU) -Os -flto -Wl,--gc-sections

CORE_SRC := $(wildcard $(CORE)/*.c $(CORE)/*.cpp $(CORE)/*.S)
CORE_OBJ := $(patsubst $(CORE)/%,$(BUILD)/core/%.o,$(CORE_SRC))
WIRE_SRC := $(ARDUINO)/libraries/Wire/src/Wire.cpp $(ARDUINO)/libraries/Wire/src/utility/twi.c
WIRE_OBJ := $(patsubst $(ARDUINO)/libraries/Wire/src/%,$(BUILD)/wire/%.o,$(WIRE_SRC))

.PHONY: all clean
all: $(BUILD)/servo_receiver.hex $(BUILD)/sensor_streamer.hex $(BUILD)/ankle-simavr

$(BUILD)/core/%.c.o: $(CORE)/%.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -c $< -o $@
# avr-gcc 5's float.h defines DECIMAL_DIG for C99 only; the core's WString.cpp needs it in C++
$(BUILD)/core/%.cpp.o: $(CORE)/%.cpp
	@mkdir -p $(dir $@)
	$(CXX) $(CXXFLAGS) -DDECIMAL_DIG=__DECIMAL_DIG__ -w -c $< -o $@
$(BUILD)/core/%.S.o: $(CORE)/%.S
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -x assembler-with-cpp -c $< -o $@
$(BUILD)/wire/%.c.o: $(ARDUINO)/libraries/Wire/src/%.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -w -c $< -o $@
$(BUILD)/wire/%.cpp.o: $(ARDUINO)/libraries/Wire/src/%.cpp
	@mkdir -p $(dir $@)
	$(CXX) $(CXXFLAGS) -w -c $< -o $@

$(BUILD)/core.a: $(CORE_OBJ)
	rm -f $@ && avr-gcc-ar rcs $@ $^

# a sketch is C++ with Arduino.h included first, as the IDE builds it
vpath %.ino servo_receiver sensor_streamer
$(BUILD)/%.ino.o: %.ino protocol.h
	@mkdir -p $(dir $@)
	$(CXX) $(CXXFLAGS) -Werror -x c++ -include Arduino.h -c $< -o $@

$(BUILD)/servo_receiver.elf: $(BUILD)/servo_receiver.ino.o $(BUILD)/core.a
	$(CXX) $(LDFLAGS) -o $@ $^
$(BUILD)/sensor_streamer.elf: $(BUILD)/sensor_streamer.ino.o $(WIRE_OBJ) $(BUILD)/core.a
	$(CXX) $(LDFLAGS) -o $@ $^

$(BUILD)/%.hex: $(BUILD)/%.elf
	avr-objcopy -O ihex -R .eeprom $< $@
	avr-size $<

$(BUILD)/ankle-simavr: simavr/ankle_simavr.c simavr/sensor_bus.c simavr/sensor_bus.h
	@mkdir -p $(dir $@)
	gcc -O2 -Wall -Wextra -Werror -I/usr/include/simavr -o $@ simavr/ankle_simavr.c simavr/sensor_bus.c \
		-lsimavr -lutil -lpthread -lm

clean:
	rm -rf $(BUILD)
