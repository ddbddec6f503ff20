// Sensor streamer (Arduino Uno, ATmega328P): reads both plantar modules, ten MLX90393 (five
// per module, the same five addresses on each) through a TCA9548A I2C multiplexer on the
// Uno's one bus (channel 0 rearfoot, channel 1 forefoot), and sends one framed SENSOR packet
// (protocol.h) every 10 ms with the board's time and the ankle encoder's angle (A0).
// 177-byte packets at 500000 baud (exact on a 16 MHz Uno, and the USB bridge's rate) take
// 3.5 ms; 115200 would take 15.4 ms, more than the period. Host side: sensor.modules 2 and
// sensor.baud 500000 in configs/hardware.yaml. The MLX90393 is driven directly (its
// datasheet's command set), so no library outside arduino-core-avr is needed.
// A chip that does not answer, answers with the ERROR bit, has been reset (RS) or whose
// readings stop changing (a frozen ADC) is sent as NaN, never as its last values; a hung bus
// (the I2C timeout) makes the whole frame NaN. The host refuses such frames (its watchdog then
// sets the safe damper).
#include <Arduino.h>
#include <Wire.h>
#include "../protocol.h"

const uint8_t MODULES = 2, CHIPS_PER_MODULE = 5, CHIPS = MODULES * CHIPS_PER_MODULE;
const uint8_t MUX_ADDRESS = 0x70;  // TCA9548A, A0..A2 low
const uint8_t ADDRESSES[CHIPS_PER_MODULE] = {0x0C, 0x0D, 0x0E, 0x0F, 0x10};
const uint32_t BAUD = 500000;
const uint32_t PERIOD_US = 10000;  // 100 Hz
const uint32_t I2C_TIMEOUT_US = 1000;  // the longest transaction takes ~0.3 ms at 400 kHz
const int ENCODER_PIN = A0;        // 0..5 V over -90..+90 deg, or -1 for none (NaN is sent)

// MLX90393 commands (datasheet): start single measurement, read measurement, write register;
// the low nibble selects z, y, x and t. The status byte: ERROR, RS (reset) and D1:D0.
const uint8_t CMD_SM = 0x3F, CMD_RM = 0x4F, CMD_WR = 0x60;
const uint8_t ST_SM_MODE = 0x20, ST_ERROR = 0x10, ST_RS = 0x04, ST_D = 0x03;
// The eFlesh / AnySkin read-out (the sensing simulator's LSB): gain 4x, RES 2 on every axis
// (unsigned, 0 uT at 32768), HALLCONF 0xC; DIG_FILT 2, OSR 1, OSR2 0.
const uint8_t GAIN_SEL = 1, HALLCONF = 0x0C, RES = 2, DIG_FILT = 2, OSR = 1, OSR2 = 0;
const float UT_PER_LSB_XY = 2.403f, UT_PER_LSB_Z = 3.872f;  // datasheet, GAIN_SEL 1, RES 2
// The datasheet's conversion time of t, x, y, z: 0.264 + 0.432 + 3 (2 + 2^DIG_FILT) 2^OSR 0.064
// + 0.192 2^OSR2 ms = 3.19 ms, and 10 % for the chips' oscillator spread.
const uint16_t CONVERSION_US = (uint16_t)(1.1f * (264 + 432 + 3 * (2 + (1 << DIG_FILT)) * (1 << OSR) * 64 + 192 * (1 << OSR2)));
const uint8_t STUCK_READS = 6;  // identical x, y, z this many reads in a row: a frozen ADC

float values[4 * CHIPS];
bool configured[CHIPS];
uint8_t last_raw[CHIPS][6];
uint8_t same_reads[CHIPS];
uint16_t seq = 0;
uint32_t next_us = 0;
// The packet being sent: fed to the UART's 64-byte buffer as it drains (pump), so its 3.5 ms
// overlap the next frame's start of conversions instead of blocking the loop
uint8_t packet[ankle::HEADER_BYTES + 8 + 16 * CHIPS + ankle::CRC_BYTES];
uint16_t packet_len = 0, packet_sent = 0;

void pump() {
  while (packet_sent < packet_len && Serial.availableForWrite() > 0) Serial.write(packet[packet_sent++]);
}

// The bus hung (Wire's timeout fired and reset the TWI): nothing more this frame.
bool bus_hung() {
  if (!Wire.getWireTimeoutFlag()) return false;
  Wire.clearWireTimeoutFlag();
  return true;
}

bool select_module(uint8_t m) {
  Wire.beginTransmission(MUX_ADDRESS);
  Wire.write((uint8_t)(1 << m));
  return Wire.endTransmission() == 0;
}

// One MLX90393 command and its reply (status first); the status, or -1 if the chip did not answer.
int16_t command(uint8_t address, const uint8_t* bytes, uint8_t n, uint8_t* reply, uint8_t reply_n) {
  Wire.beginTransmission(address);
  Wire.write(bytes, n);
  if (Wire.endTransmission() != 0) return -1;
  if (Wire.requestFrom(address, reply_n) != reply_n) return -1;
  for (uint8_t k = 0; k < reply_n; ++k) reply[k] = (uint8_t)Wire.read();
  return reply[0];
}

bool write_register(uint8_t address, uint8_t reg, uint16_t value) {
  uint8_t bytes[4] = {CMD_WR, (uint8_t)(value >> 8), (uint8_t)value, (uint8_t)(reg << 2)}, status;
  int16_t s = command(address, bytes, 4, &status, 1);
  return s >= 0 && !(s & ST_ERROR);
}

bool configure(uint8_t address) {
  return write_register(address, 0, (uint16_t)(GAIN_SEL << 4 | HALLCONF)) &&
         write_register(address, 2, (uint16_t)(OSR2 << 11 | RES << 9 | RES << 7 | RES << 5 | DIG_FILT << 2 | OSR));
}

void set_nan(uint8_t k) { values[4 * k] = values[4 * k + 1] = values[4 * k + 2] = values[4 * k + 3] = NAN; }

// Start chip k's conversion; whether it took the command.
bool start(uint8_t k) {
  uint8_t address = ADDRESSES[k % CHIPS_PER_MODULE], status;
  if (!configured[k] && !(configured[k] = configure(address))) return false;
  int16_t s = command(address, &CMD_SM, 1, &status, 1);
  if (s >= 0 && (s & ST_RS)) configured[k] = false;  // it lost its settings: set them next frame
  return s >= 0 && (s & (ST_ERROR | ST_RS)) == 0 && (s & ST_SM_MODE);
}

// t degC, x, y, z uT of chip k, or NaN (no answer, ERROR, RS, a short reply, a frozen ADC)
void read_chip(uint8_t k) {
  uint8_t cmd = CMD_RM, r[9];
  set_nan(k);
  int16_t s = command(ADDRESSES[k % CHIPS_PER_MODULE], &cmd, 1, r, 9);
  if (s < 0) return;
  if (s & ST_RS) configured[k] = false;
  if ((s & (ST_ERROR | ST_RS)) || (s & ST_D) != 3) return;
  bool same = memcmp(last_raw[k], r + 3, 6) == 0;
  memcpy(last_raw[k], r + 3, 6);
  same_reads[k] = same ? (uint8_t)(same_reads[k] + 1) : 0;
  if (same_reads[k] + 1 >= STUCK_READS) return;
  values[4 * k] = 25.0f + ((float)(((uint16_t)r[1] << 8) | r[2]) - 46244.0f) / 45.2f;
  values[4 * k + 1] = ((float)(((uint16_t)r[3] << 8) | r[4]) - 32768.0f) * UT_PER_LSB_XY;
  values[4 * k + 2] = ((float)(((uint16_t)r[5] << 8) | r[6]) - 32768.0f) * UT_PER_LSB_XY;
  values[4 * k + 3] = ((float)(((uint16_t)r[7] << 8) | r[8]) - 32768.0f) * UT_PER_LSB_Z;
}

// The host's HELLO (it asks for a new count: the board may have restarted) is answered between
// two SENSOR packets with a WELCOME that echoes its nonce and gives the last seq sent. The
// board only ever reads HELLOs (13 bytes): a sliding window of that length is its decoder.
const uint8_t HELLO_BYTES = ankle::HEADER_BYTES + ankle::COMMAND_PAYLOAD_BYTES + ankle::CRC_BYTES;
uint8_t hello[HELLO_BYTES];
uint8_t hello_have = 0;
uint8_t hello_nonce[4];
bool hello_pending = false;

__attribute__((noinline)) bool hello_complete() {
  return hello[0] == ankle::SYNC0 && hello[1] == ankle::SYNC1 && hello[2] == ankle::TYPE_HELLO &&
         ankle::get_u16(hello + 5) == ankle::COMMAND_PAYLOAD_BYTES &&
         ankle::get_u16(hello + HELLO_BYTES - 2) == ankle::crc16(hello + 2, HELLO_BYTES - 4);
}

__attribute__((noinline)) void answer_hello() {  // noinline: loop()'s own code stays as it was
  while (Serial.available() > 0) {
    uint8_t byte = (uint8_t)Serial.read();
    if (hello_have == 0 && byte != ankle::SYNC0) continue;  // one compare a byte between packets
    if (hello_have == HELLO_BYTES) { memmove(hello, hello + 1, HELLO_BYTES - 1); --hello_have; }
    hello[hello_have++] = byte;
    if (hello_have == HELLO_BYTES && hello_complete()) {
      memcpy(hello_nonce, hello + ankle::HEADER_BYTES, 4);
      hello_pending = true;
      hello_have = 0;
    }
  }
  if (!hello_pending) return;
  pump();  // the SENSOR packet on its way goes out first, whole
  if (packet_sent < packet_len) return;
  uint8_t payload[ankle::COMMAND_PAYLOAD_BYTES];  // sent as the packets are, by pump()
  uint16_t n = ankle::welcome_payload(hello_nonce, (uint16_t)(seq - 1), payload);
  packet_len = ankle::encode(ankle::TYPE_WELCOME, 0, payload, n, packet);
  packet_sent = 0;
  hello_pending = false;
}

void setup() {
  Serial.begin(BAUD);
  Wire.begin();
  Wire.setClock(400000);
  Wire.setWireTimeout(I2C_TIMEOUT_US, true);  // a hung bus must not hang the board
  next_us = micros();
}

void loop() {
  answer_hello();  // between frames, once the last packet is out
  if ((int32_t)(micros() - next_us) < 0) return;
  next_us += PERIOD_US;
  if ((int32_t)(micros() - next_us) > 0) next_us = micros() + PERIOD_US;  // late: no burst to catch up
  bool started[CHIPS], hung = false;
  uint32_t first_us = micros();
  for (uint8_t m = 0; m < MODULES; ++m) {
    bool selected = !hung && select_module(m);
    for (uint8_t i = 0; i < CHIPS_PER_MODULE; ++i) {
      uint8_t k = m * CHIPS_PER_MODULE + i;
      started[k] = selected && !hung && start(k);
      hung = hung || bus_hung();
      pump();
    }
  }
  while ((uint32_t)(micros() - first_us) < CONVERSION_US) pump();  // chip 0 started first, and finishes first
  while (packet_sent < packet_len) pump();  // the last packet is out before this one is built
  for (uint8_t m = 0; m < MODULES; ++m) {
    bool selected = !hung && select_module(m);
    for (uint8_t i = 0; i < CHIPS_PER_MODULE; ++i) {
      uint8_t k = m * CHIPS_PER_MODULE + i;
      if (selected && !hung && started[k]) read_chip(k);
      else set_nan(k);
      hung = hung || bus_hung();
    }
  }
  if (hung)
    for (uint8_t k = 0; k < CHIPS; ++k) set_nan(k);
  float ankle_deg = ENCODER_PIN >= 0 ? (analogRead(ENCODER_PIN) + 0.5f - 512.0f) * (180.0f / 1024.0f) : NAN;
  uint8_t payload[8 + 16 * CHIPS];
  uint16_t n = ankle::sensor_payload(millis(), values, CHIPS, ankle_deg, payload);
  packet_len = ankle::encode(ankle::TYPE_SENSOR, seq++, payload, n, packet);
  packet_sent = 0;
  pump();
}
