# chaos_patrol firmware: `make` builds every image into build/ (git-ignored).
#   dongle    ATmega328P  USB-serial 9600 <-> NRF24L01 relay (laptop side)
#   base      ATmega2560  the robot over the NRF24L01
#   base_usb  ATmega2560  the robot over USART0 (USB cable, no radio)
# Each image gives build/<image>.elf, .hex (flash) and .lst (disassembly); `make size`
# prints avr-size. Robot constants: ROBOT_* in app/robot_config.h, e.g.
#   make ROBOT_MICROSTEPS=16
# docs/firmware.md: wiring, flashing (avrdude), fuses, key provisioning, bring-up.

CC := avr-gcc
OBJCOPY := avr-objcopy
OBJDUMP := avr-objdump
SIZE := avr-size
BUILD ?= build

WARN := -Wall -Wextra -Werror -Wshadow -Wstrict-prototypes -Wmissing-prototypes \
        -Wpointer-arith -Wcast-align -Wundef -Wno-unused-parameter
CFLAGS := -std=c99 -Os -g -DF_CPU=16000000UL $(WARN) -ffunction-sections -fdata-sections \
          -fshort-enums -Icore -Idrivers -Iboard -Iapp
LDFLAGS := -Wl,--gc-sections
ROBOT_DEFS := $(foreach v,$(filter ROBOT_%,$(.VARIABLES)),-D$(v)=$($(v)))

CORE := $(wildcard core/*.c)
BASE_SRC := app/base.c $(CORE) drivers/mpu6050.c board/board_avr.c board/board_atmega2560.c
dongle_SRC := app/dongle.c core/frame.c drivers/nrf24.c board/board_avr.c \
              board/board_atmega328p.c
dongle_MCU := atmega328p
dongle_DEFS :=
base_SRC := $(BASE_SRC) drivers/nrf24.c
base_MCU := atmega2560
base_DEFS := -DBASE_RADIO=1
base_usb_SRC := $(BASE_SRC)
base_usb_MCU := atmega2560
base_usb_DEFS := -DBASE_RADIO=0

IMAGES := dongle base base_usb
# not an image: times the main loop's work for benchmarks/bench_firmware.py
avr_cost_SRC := test/avr_cost.c $(CORE) board/board_avr.c board/board_atmega2560.c
avr_cost_MCU := atmega2560
avr_cost_DEFS :=

all: $(foreach i,$(IMAGES),$(BUILD)/$(i).hex $(BUILD)/$(i).lst)

define image
$(1)_OBJ := $$(patsubst %.c,$(BUILD)/obj/$(1)/%.o,$$($(1)_SRC))
$(BUILD)/obj/$(1)/%.o: %.c $$(wildcard */*.h) Makefile
	@mkdir -p $$(dir $$@)
	$$(CC) -mmcu=$$($(1)_MCU) $$(CFLAGS) $$($(1)_DEFS) $$(ROBOT_DEFS) -c $$< -o $$@
$(BUILD)/$(1).elf: $$($(1)_OBJ)
	$$(CC) -mmcu=$$($(1)_MCU) $$(CFLAGS) $$(LDFLAGS) $$^ -o $$@
endef
$(foreach i,$(IMAGES) avr_cost,$(eval $(call image,$(i))))

$(BUILD)/%.hex: $(BUILD)/%.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

$(BUILD)/%.lst: $(BUILD)/%.elf
	$(OBJDUMP) -d -S $< > $@

size: all
	@for i in $(IMAGES); do $(SIZE) --format=avr --mcu=$$($(MAKE) -s mcu-$$i) $(BUILD)/$$i.elf; done

mcu-%:
	@echo $($*_MCU)

cost: $(BUILD)/avr_cost.elf

clean:
	rm -rf $(BUILD)

.PHONY: all size cost clean
.SECONDARY:
