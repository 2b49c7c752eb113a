# CoboGuider bracelet firmware.
#   make avr    the sketch for an ATmega328P (Uno/Nano) with Debian's gcc-avr, avr-libc and
#               arduino-core-avr: $(BUILD)/bracelet.hex, and its flash/RAM use (avr-size)
#   make host   the protocol core on a host pseudo-terminal: $(BUILD)/bracelet-host
#   make upload PORT=/dev/ttyUSB0   flash an Uno/Nano with avrdude (new bootloader: 115200 baud)
BUILD ?= build
ARDUINO ?= /usr/share/arduino/hardware/arduino/avr
MCU ?= atmega328p
F_CPU ?= 16000000L

CORE := $(ARDUINO)/cores/arduino
VARIANT := $(ARDUINO)/variants/standard
CORE_C := $(wildcard $(CORE)/*.c)
CORE_CPP := $(wildcard $(CORE)/*.cpp)
CORE_S := $(wildcard $(CORE)/*.S)
SRC := src/protocol.cpp src/cues.cpp
HEADERS := src/protocol.h src/cues.h

AVR_FLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR \
	-I$(CORE) -I$(VARIANT) -Os -ffunction-sections -fdata-sections -flto
AVR_CFLAGS := $(AVR_FLAGS) -std=gnu11
AVR_CXXFLAGS := $(AVR_FLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -fpermissive
AVR_OBJ := $(patsubst $(CORE)/%,$(BUILD)/avr/core/%.o,$(CORE_C) $(CORE_CPP) $(CORE_S)) \
	$(patsubst %,$(BUILD)/avr/%.o,$(SRC)) $(BUILD)/avr/bracelet.ino.o

.PHONY: avr host upload clean
avr: $(BUILD)/bracelet.hex
	avr-size -C --mcu=$(MCU) $(BUILD)/bracelet.elf

host: $(BUILD)/bracelet-host

$(BUILD)/bracelet-host: host/main.cpp $(SRC) $(HEADERS)
	@mkdir -p $(dir $@)
	g++ -std=c++11 -O2 -Wall -Wextra -Werror -o $@ host/main.cpp $(SRC)

$(BUILD)/avr/core/%.c.o: $(CORE)/%.c
	@mkdir -p $(dir $@)
	avr-gcc $(AVR_CFLAGS) -w -c $< -o $@
# The core's WString.cpp reads DECIMAL_DIG from <float.h>, which gcc-avr 5.4 defines for C99 only.
$(BUILD)/avr/core/%.cpp.o: $(CORE)/%.cpp
	@mkdir -p $(dir $@)
	avr-g++ $(AVR_CXXFLAGS) -DDECIMAL_DIG=__DECIMAL_DIG__ -w -c $< -o $@
$(BUILD)/avr/core/%.S.o: $(CORE)/%.S
	@mkdir -p $(dir $@)
	avr-gcc $(AVR_FLAGS) -x assembler-with-cpp -c $< -o $@
$(BUILD)/avr/src/%.cpp.o: src/%.cpp $(HEADERS)
	@mkdir -p $(dir $@)
	avr-g++ $(AVR_CXXFLAGS) -Wall -Wextra -Werror -c $< -o $@
$(BUILD)/avr/bracelet.ino.o: bracelet.ino $(HEADERS)
	@mkdir -p $(dir $@)
	avr-g++ $(AVR_CXXFLAGS) -Wall -Wextra -Werror -x c++ -c $< -o $@

$(BUILD)/bracelet.elf: $(AVR_OBJ)
	avr-gcc -mmcu=$(MCU) -Os -flto -fuse-linker-plugin -Wl,--gc-sections -o $@ $^ -lm

$(BUILD)/bracelet.hex: $(BUILD)/bracelet.elf
	avr-objcopy -O ihex -R .eeprom $< $@

upload: $(BUILD)/bracelet.hex
	avrdude -p $(MCU) -c arduino -P $(PORT) -b 115200 -U flash:w:$<:i

clean:
	rm -rf $(BUILD)
