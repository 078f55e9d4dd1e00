# softcath firmware (ATmega2560, avr-gcc), its host-side unit tests, and the
# simavr harness. `make` (or `make -C firmware` from the top) builds into build/:
#   softcath.elf / .hex     the firmware for an Arduino Mega 2560
#   softcath_test.elf       the same with FW_TEST_HOOKS (a frame that hangs the
#                           loop, to test the AVR watchdog in simavr); never flash it
#   libfwcore.so            the firmware's logic compiled for the host (ctypes)
#   test_fw                 host unit tests of that logic (run: make check)
#   softcath-harness        libsimavr co-simulation harness (../harness)
# `make flash PORT=/dev/ttyACM0` writes softcath.hex through the Mega's bootloader
# (avrdude, STK500v2 at 115200 baud) and verifies it.
# `make BAUD=115200` builds the fallback link rate into build-115200/ (flash it
# with `make flash BAUD=115200 PORT=...`; the host then needs --baud 115200).

BAUD    ?= 500000
ifeq ($(BAUD),500000)
BUILD   ?= build
else
BUILD   ?= build-$(BAUD)
endif
MCU     := atmega2560
F_CPU   := 16000000UL
AVRCC   ?= avr-gcc
OBJCOPY ?= avr-objcopy
AVRSIZE ?= avr-size
HOSTCC  ?= gcc
PORT    ?= /dev/ttyACM0
AVRDUDE ?= avrdude

CORE_SRC := src/fw_core.c src/proto.c
AVR_SRC  := src/main.c $(CORE_SRC)
HDR      := src/fw_core.h src/proto.h src/crc_table.inc src/pins.h
AVRFLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DFW_BAUD=$(BAUD)UL -O2 -flto -std=gnu99 -Wall -Wextra -Werror \
            -ffunction-sections -fdata-sections -Wl,--gc-sections
HOSTFLAGS := -O2 -std=gnu99 -Wall -Wextra -Werror -Isrc

SIMAVR_CFLAGS := $(shell pkg-config --cflags simavr 2>/dev/null)
SIMAVR_LIBS   := -lsimavr -lelf -lutil

.PHONY: all firmware host harness check size flash clean

all: firmware host harness

firmware: $(BUILD)/softcath.elf $(BUILD)/softcath.hex $(BUILD)/softcath_test.elf
host: $(BUILD)/libfwcore.so $(BUILD)/test_fw
harness: $(BUILD)/softcath-harness

$(BUILD):
	mkdir -p $@

$(BUILD)/softcath.elf: $(AVR_SRC) $(HDR) | $(BUILD)
	$(AVRCC) $(AVRFLAGS) -o $@ $(AVR_SRC)

$(BUILD)/softcath_test.elf: $(AVR_SRC) $(HDR) | $(BUILD)
	$(AVRCC) $(AVRFLAGS) -DFW_TEST_HOOKS -o $@ $(AVR_SRC)

$(BUILD)/softcath.hex: $(BUILD)/softcath.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

$(BUILD)/libfwcore.so: $(CORE_SRC) $(HDR) | $(BUILD)
	$(HOSTCC) $(HOSTFLAGS) -shared -fPIC -o $@ $(CORE_SRC)

$(BUILD)/test_fw: test/test_fw.c $(CORE_SRC) $(HDR) | $(BUILD)
	$(HOSTCC) $(HOSTFLAGS) -o $@ test/test_fw.c $(CORE_SRC)

$(BUILD)/softcath-harness: ../harness/softcath_harness.c src/pins.h | $(BUILD)
	$(HOSTCC) -O2 -std=gnu99 -Wall -Wextra -Isrc $(SIMAVR_CFLAGS) -o $@ $< $(SIMAVR_LIBS)

check: $(BUILD)/test_fw
	./$(BUILD)/test_fw test/protocol_vectors.txt

size: $(BUILD)/softcath.elf
	$(AVRSIZE) -C --mcu=$(MCU) $<

# The Mega 2560's bootloader speaks STK500v2 at 115200 baud; avrdude resets the
# board by toggling DTR when it opens the port, writes, then reads back and
# compares (it fails on a mismatch). -D: the bootloader erases each page as it
# writes it, and a chip erase would not work through it.
flash: $(BUILD)/softcath.hex
	$(AVRDUDE) -p m2560 -c wiring -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD) build-*
