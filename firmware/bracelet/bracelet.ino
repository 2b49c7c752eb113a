// CoboGuider bracelet: board layer for an ATmega328P board (Arduino Uno / Nano, 16 MHz).
//
// Speaks the CoboGuider haptic protocol (docs/haptic-protocol.md) on the hardware serial port:
// USB, or a Bluetooth SPP module (HC-05 class) on pins 0/1 set to 115200 baud. Everything the
// protocol says lives in src/ (portable C++, also built for the host and tested against the
// Python driver); this file only moves bytes and writes pins. Wiring and parts: docs/bracelet.md.
#include <Arduino.h>
#include <avr/wdt.h>

#include "src/cues.h"
#include "src/protocol.h"

// Pins (Uno/Nano). 5 and 6 are Timer0's PWM outputs (976 Hz); Timer1 makes the servo pulses on 9.
const uint8_t kLeftMotorPin = 5;
const uint8_t kRightMotorPin = 6;
const uint8_t kServoPin = 9;  // OC1A; leave unconnected when the build has no servo
const uint32_t kBaud = 115200;

bracelet::Device device(bracelet::kDefaultWatchdogMs);

// Timer1, fast PWM with TOP = ICR1 (mode 14), clock / 8: 0.5 us ticks, 20 ms (50 Hz) period.
void setup_servo_timer() {
  pinMode(kServoPin, OUTPUT);
  TCCR1A = _BV(COM1A1) | _BV(WGM11);
  TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS11);
  ICR1 = 39999;
  OCR1A = 2 * bracelet::kDefaultActuators.servo_centre_us;
}

void write_outputs(const bracelet::Outputs& out) {
  analogWrite(kLeftMotorPin, out.left_duty);
  analogWrite(kRightMotorPin, out.right_duty);
  OCR1A = 2 * out.servo_us;
}

void setup() {
  pinMode(kLeftMotorPin, OUTPUT);
  pinMode(kRightMotorPin, OUTPUT);
  write_outputs(bracelet::render(device.state(), 0, bracelet::kDefaultActuators));
  setup_servo_timer();
  Serial.begin(kBaud);
  // The chip's own watchdog: firmware that stops running its loop resets the board within
  // 250 ms, and a reset leaves every pin an input: both motors off. (Needs Optiboot, the Uno's
  // and the new Nano bootloader; the old Nano bootloader loops on a watchdog reset.)
  wdt_enable(WDTO_250MS);
}

void loop() {
  wdt_reset();
  const uint32_t now = millis();
  while (Serial.available() > 0) {
    if (device.receive(static_cast<uint8_t>(Serial.read()), now)) {
      Serial.write(device.reply(), device.reply_length());
    }
  }
  if (device.poll(now)) Serial.write(device.reply(), device.reply_length());
  write_outputs(bracelet::render(device.state(), now - device.mode_since_ms(), bracelet::kDefaultActuators));
}
