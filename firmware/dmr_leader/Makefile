# make                      build dmr_leader.elf / .hex (avr-gcc, avr-libc: Debian gcc-avr avr-libc)
# make upload PORT=/dev/ttyUSB0   flash an Uno/Nano over its bootloader (Debian avrdude)
# make API_MODE=1|0         API mode 1 or transparent radios (default 2)
MCU ?= atmega328p
F_CPU ?= 16000000UL
API_MODE ?= 2
PORT ?= /dev/ttyUSB0
UPLOAD_BAUD ?= 115200   # Uno; the old Nano bootloader wants 57600
OUT ?= .
CXXFLAGS = -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DDMR_API_MODE=$(API_MODE) -Os -std=gnu++11 -Wall -Wextra -Werror \
           -ffunction-sections -fdata-sections -fno-exceptions -fno-threadsafe-statics
LDFLAGS = -mmcu=$(MCU) -Wl,--gc-sections

$(OUT)/dmr_leader.hex: $(OUT)/dmr_leader.elf
	avr-objcopy -O ihex -R .eeprom $< $@
	avr-size --format=avr --mcu=$(MCU) $<

$(OUT)/dmr_leader.elf: dmr_leader.cpp link.cpp link.h config.h
	avr-g++ $(CXXFLAGS) dmr_leader.cpp link.cpp $(LDFLAGS) -o $@

upload: $(OUT)/dmr_leader.hex
	avrdude -p $(MCU) -c arduino -P $(PORT) -b $(UPLOAD_BAUD) -U flash:w:$<:i

.PHONY: upload
