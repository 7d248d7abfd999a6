# cp_simavr (the simulation harness, host gcc + libsimavr) and its own test firmware.
#   make -C firmware/sim            builds build/cp_simavr and build/simtest_{base,dongle}.elf
# Needs gcc, libsimavr-dev (Debian/Ubuntu: apt install libsimavr-dev) and, for the test
# firmware, gcc-avr and avr-libc.

BUILD   ?= build
CC      ?= cc
AVRCC   ?= avr-gcc
# simavr.pc names libelf as a private requirement, which has no .pc file on Debian: only
# take the include directory from it
SIMAVR_INC := $(shell pkg-config --variable=includedir simavr 2>/dev/null || echo /usr/include)
CFLAGS  ?= -O2 -g
CFLAGS  += -std=gnu11 -Wall -Wextra -Wno-unused-parameter -I$(SIMAVR_INC)/simavr
LDLIBS  += -lsimavr -lm

AVRFLAGS = -std=gnu99 -Os -Wall -Wextra -DF_CPU=16000000UL -ffunction-sections -Wl,--gc-sections

all: $(BUILD)/cp_simavr $(BUILD)/simtest_base.elf $(BUILD)/simtest_dongle.elf

$(BUILD)/cp_simavr: harness.c nrf24.c mpu6050.c nrf24.h mpu6050.h | $(BUILD)
	$(CC) $(CFLAGS) -o $@ harness.c nrf24.c mpu6050.c $(LDLIBS)

$(BUILD)/simtest_base.elf: test/simtest.c | $(BUILD)
	$(AVRCC) -mmcu=atmega2560 $(AVRFLAGS) -o $@ $<

$(BUILD)/simtest_dongle.elf: test/simtest.c | $(BUILD)
	$(AVRCC) -mmcu=atmega328p $(AVRFLAGS) -o $@ $<

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)

.PHONY: all clean
