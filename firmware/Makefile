# imitbot firmware for the Arduino Mega 2560 (atmega2560, 16 MHz), built with Debian's avr-gcc and
# the Arduino core from arduino-core-avr; plus the host C test and the simavr board runner.
#
#   make            build/imitbot.elf (+ .hex) and print its flash and RAM use
#   make test       host test of protocol.c and mixing.h against tests/vectors
#   make runner     build/board_runner, the simavr board with UART0 on a pty

ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR    := $(ARDUINO_DIR)/cores/arduino
VARIANT_DIR := $(ARDUINO_DIR)/variants/mega
MCU         := atmega2560
F_CPU       := 16000000L
B           := build

# A 32-bit build id reported in HELLO: the commit the firmware was built from, 0 outside git.
BUILD_ID ?= 0x$(shell git rev-parse --short=8 HEAD 2>/dev/null || echo 0)

AVR_CC   := avr-gcc
AVR_CXX  := avr-g++
AVR_FLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_MEGA2560 -DARDUINO_ARCH_AVR \
	-I$(CORE_DIR) -I$(VARIANT_DIR) -Os -g -ffunction-sections -fdata-sections -MMD
# gcc-avr 5.4's <float.h> lacks DECIMAL_DIG in C++11 mode, which the core's headers expect.
AVR_CXXFLAGS := $(AVR_FLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -DDECIMAL_DIG=__DECIMAL_DIG__
AVR_CFLAGS   := $(AVR_FLAGS) -std=gnu11

CORE_SRC := $(wildcard $(CORE_DIR)/*.c $(CORE_DIR)/*.cpp $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst $(CORE_DIR)/%,$(B)/core/%.o,$(CORE_SRC))
SKETCH_OBJ := $(B)/imitbot/imitbot.ino.o $(B)/imitbot/protocol.c.o

.PHONY: all size test runner clean
all: $(B)/imitbot.elf $(B)/imitbot.hex size

$(B)/core/%.c.o: $(CORE_DIR)/%.c
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_CFLAGS) -w -c $< -o $@
$(B)/core/%.cpp.o: $(CORE_DIR)/%.cpp
	@mkdir -p $(@D)
	$(AVR_CXX) $(AVR_CXXFLAGS) -w -c $< -o $@
$(B)/core/%.S.o: $(CORE_DIR)/%.S
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_FLAGS) -x assembler-with-cpp -c $< -o $@
$(B)/core.a: $(CORE_OBJ)
	avr-gcc-ar rcs $@ $^

$(B)/imitbot/imitbot.ino.o: imitbot/imitbot.ino
	@mkdir -p $(@D)
	$(AVR_CXX) $(AVR_CXXFLAGS) -DIMITBOT_BUILD=$(BUILD_ID)UL -Wall -Wextra -x c++ -c $< -o $@
$(B)/imitbot/protocol.c.o: imitbot/protocol.c
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_CFLAGS) -Wall -Wextra -c $< -o $@

$(B)/imitbot.elf: $(SKETCH_OBJ) $(B)/core.a
	$(AVR_CC) -mmcu=$(MCU) -Os -Wl,--gc-sections -o $@ $(SKETCH_OBJ) $(B)/core.a -lm
$(B)/imitbot.hex: $(B)/imitbot.elf
	avr-objcopy -O ihex -R .eeprom $< $@

size: $(B)/imitbot.elf
	@avr-size --format=avr --mcu=$(MCU) $< | grep -E 'Program|Data'

# ---- host side ----
HOST_CFLAGS := -std=c11 -O1 -g -Wall -Wextra -Werror
$(B)/test_vectors: test/test_vectors.c test/minijson.c test/minijson.h imitbot/protocol.c imitbot/protocol.h imitbot/mixing.h
	@mkdir -p $(B)
	gcc $(HOST_CFLAGS) -o $@ test/test_vectors.c test/minijson.c imitbot/protocol.c
test: $(B)/test_vectors
	$(B)/test_vectors ../tests/vectors/protocol.json ../tests/vectors/mixing.json

SIMAVR_CFLAGS := $(shell pkg-config --cflags simavr simavrparts 2>/dev/null || echo -I/usr/include/simavr -I/usr/include/simavr/parts)
SIMAVR_LIBS   := $(shell pkg-config --libs simavr simavrparts 2>/dev/null || echo -lsimavr -lsimavrparts)
$(B)/board_runner: simavr/board_runner.c
	@mkdir -p $(B)
	gcc -std=gnu11 -O2 -g -Wall -Wextra $(SIMAVR_CFLAGS) -o $@ $< $(SIMAVR_LIBS) -lelf -lpthread -lutil
runner: $(B)/board_runner

clean:
	rm -rf $(B)

-include $(shell find $(B) -name '*.d' 2>/dev/null)
