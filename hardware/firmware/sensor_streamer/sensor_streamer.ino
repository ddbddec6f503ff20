// Sensor streamer (Arduino Uno, ATmega328P): reads one AnySkin-style module of five MLX90393
// over I2C at 400 kHz and sends one framed SENSOR packet (protocol.h) every 10 ms with the
// board's time and, if an encoder is fitted, the ankle angle (NaN otherwise).
// The Uno has one I2C bus, so one module (5 chips, 97-byte packets: 8.4 ms at 115200 baud);
// a second module needs a second bus or an I2C multiplexer (and >= 230400 baud). Host side:
// sensor.modules=1 in configs/hardware.yaml. The MLX90393 is driven directly (its datasheet's
// command set), so no library outside arduino-core-avr is needed.
#include <Arduino.h>
#include <Wire.h>
#include "../protocol.h"

const uint8_t CHIPS = 5;
const uint8_t ADDRESSES[CHIPS] = {0x0C, 0x0D, 0x0E, 0x0F, 0x10};
const uint32_t PERIOD_US = 10000;  // 100 Hz
const int ENCODER_PIN = -1;        // an analog ankle encoder, or -1 for none

// MLX90393 commands (datasheet): start single measurement, read measurement, write register;
// the low nibble selects z, y, x and t.
const uint8_t CMD_SM = 0x3F, CMD_RM = 0x4F, CMD_WR = 0x60;
const uint8_t GAIN_SEL = 7, HALLCONF = 0x0C;       // gain 1x: the widest range
const uint8_t RES_X = 1, RES_Y = 1, RES_Z = 0, DIG_FILT = 2, OSR = 1;
const float UT_PER_LSB_XY = 0.300f, UT_PER_LSB_Z = 0.242f;  // gain 1x, hallconf 0xC, RES 1 / RES 0
const uint16_t CONVERSION_US = 3000;                         // 3 axes at OSR 1, DIG_FILT 2, and t

float values[4 * CHIPS];
uint16_t seq = 0;
uint32_t next_us = 0;

bool command(uint8_t address, const uint8_t* bytes, uint8_t n, uint8_t* reply, uint8_t reply_n) {
  Wire.beginTransmission(address);
  Wire.write(bytes, n);
  if (Wire.endTransmission() != 0) return false;
  if (Wire.requestFrom(address, reply_n) != reply_n) return false;
  for (uint8_t k = 0; k < reply_n; ++k) reply[k] = (uint8_t)Wire.read();
  return (reply[0] & 0x10) == 0;  // status: ERROR bit clear
}

bool write_register(uint8_t address, uint8_t reg, uint16_t value) {
  uint8_t bytes[4] = {CMD_WR, (uint8_t)(value >> 8), (uint8_t)value, (uint8_t)(reg << 2)}, status;
  return command(address, bytes, 4, &status, 1);
}

void configure(uint8_t address) {
  write_register(address, 0, (uint16_t)(GAIN_SEL << 4 | HALLCONF));
  write_register(address, 2, (uint16_t)(RES_Z << 9 | RES_Y << 7 | RES_X << 5 | DIG_FILT << 2 | OSR));
}

// t degC, x, y, z uT of one chip; NaN when the chip did not answer (the host rejects the frame)
void read_chip(uint8_t address, float* out) {
  uint8_t cmd = CMD_RM, r[9];
  out[0] = out[1] = out[2] = out[3] = NAN;
  if (!command(address, &cmd, 1, r, 9)) return;
  out[0] = 35.0f + ((float)(((uint16_t)r[1] << 8) | r[2]) - 46244.0f) / 45.2f;
  out[1] = (int16_t)(((uint16_t)r[3] << 8) | r[4]) * UT_PER_LSB_XY;
  out[2] = (int16_t)(((uint16_t)r[5] << 8) | r[6]) * UT_PER_LSB_XY;
  out[3] = (int16_t)(((uint16_t)r[7] << 8) | r[8]) * UT_PER_LSB_Z;
}

void setup() {
  Serial.begin(115200);
  Wire.begin();
  Wire.setClock(400000);
  for (uint8_t k = 0; k < CHIPS; ++k) configure(ADDRESSES[k]);
  next_us = micros();
}

void loop() {
  if ((int32_t)(micros() - next_us) < 0) return;
  next_us += PERIOD_US;
  uint8_t status;
  for (uint8_t k = 0; k < CHIPS; ++k) command(ADDRESSES[k], &CMD_SM, 1, &status, 1);
  delayMicroseconds(CONVERSION_US);
  for (uint8_t k = 0; k < CHIPS; ++k) read_chip(ADDRESSES[k], values + 4 * k);
  float ankle_deg = ENCODER_PIN >= 0 ? (analogRead(ENCODER_PIN) - 512) * (180.0f / 1024.0f) : NAN;
  uint8_t payload[8 + 16 * CHIPS], packet[8 + 16 * CHIPS + ankle::HEADER_BYTES + ankle::CRC_BYTES];
  uint16_t n = ankle::sensor_payload(millis(), values, CHIPS, ankle_deg, payload);
  Serial.write(packet, ankle::encode(ankle::TYPE_SENSOR, seq++, payload, n, packet));
}
