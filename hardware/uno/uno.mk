# The Uno firmware (avr-gcc, plain avr-libc) and its simavr harness. Included by the
# top-level Makefile; every output lands in build/uno/ (ignored by git).
UNO_SRC := hardware/uno/firmware
UNO_HARNESS_SRC := hardware/uno/harness
UNO_BUILD := build/uno
UNO_ELF := $(UNO_BUILD)/catheter-uno.elf
UNO_HEX := $(UNO_BUILD)/catheter-uno.hex
UNO_HARNESS := $(UNO_BUILD)/uno-harness
UNO_VERSION := $(shell sed -n 's/^version = "\(.*\)"/\1/p' pyproject.toml)

AVR_CC ?= avr-gcc
AVR_OBJCOPY ?= avr-objcopy
AVR_SIZE ?= avr-size
AVR_CFLAGS := -mmcu=atmega328p -DF_CPU=16000000UL -DFIRMWARE_VERSION='"$(UNO_VERSION)"' \
	-Os -std=gnu11 -Wall -Wextra -Werror -ffunction-sections -fdata-sections \
	-fshort-enums -funsigned-char
AVR_LDFLAGS := -mmcu=atmega328p -Wl,--gc-sections
UNO_SOURCES := $(wildcard $(UNO_SRC)/*.c)
UNO_OBJECTS := $(patsubst $(UNO_SRC)/%.c,$(UNO_BUILD)/obj/%.o,$(UNO_SOURCES))
UNO_HEADERS := $(wildcard $(UNO_SRC)/*.h) hardware/uno/rig.h

HARNESS_CC ?= cc
HARNESS_CFLAGS := -O2 -std=gnu11 -Wall -Wextra -Werror -I/usr/include/simavr \
	-I/usr/include/simavr/parts
HARNESS_LIBS := -lsimavrparts -lsimavr -lelf -lpthread -lutil -lm
HARNESS_SOURCES := $(wildcard $(UNO_HARNESS_SRC)/*.c)
HARNESS_HEADERS := $(wildcard $(UNO_HARNESS_SRC)/*.h) hardware/uno/rig.h

PORT ?= /dev/ttyACM0

.PHONY: firmware harness flash firmware-size

firmware: $(UNO_HEX)
	@$(AVR_SIZE) $(UNO_ELF)

harness: $(UNO_HARNESS)

$(UNO_BUILD)/obj/%.o: $(UNO_SRC)/%.c $(UNO_HEADERS) pyproject.toml
	@mkdir -p $(dir $@)
	$(AVR_CC) $(AVR_CFLAGS) -c $< -o $@

$(UNO_ELF): $(UNO_OBJECTS)
	$(AVR_CC) $(AVR_LDFLAGS) $^ -o $@ -lm

$(UNO_HEX): $(UNO_ELF)
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

$(UNO_HARNESS): $(HARNESS_SOURCES) $(HARNESS_HEADERS)
	@mkdir -p $(dir $@)
	$(HARNESS_CC) $(HARNESS_CFLAGS) $(HARNESS_SOURCES) -o $@ $(HARNESS_LIBS)

# avr-size's view of flash (.text + .data) and RAM (.data + .bss), as docs/firmware.md reports
firmware-size: $(UNO_ELF)
	$(AVR_SIZE) --format=avr --mcu=atmega328p $(UNO_ELF) 2>/dev/null || $(AVR_SIZE) $(UNO_ELF)

# Through the Uno's bootloader (what the IDE does); -D keeps the EEPROM, and so the latch.
flash: $(UNO_HEX)
	avrdude -p atmega328p -c arduino -P $(PORT) -b 115200 -D -U flash:w:$(UNO_HEX):i
