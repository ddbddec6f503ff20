// Sensor streamer: reads five or ten MLX90393 (one or two AnySkin-style modules) over I2C at
// 400 kHz and sends one framed SENSOR packet (protocol.h) per period, with the board's time
// and, if an encoder is fitted, the ankle angle (NaN otherwise).
#include <Wire.h>
#include <Adafruit_MLX90393.h>
#include "../protocol.h"

const uint8_t CHIPS = 10;                     // 5 per module; modules: rearfoot then forefoot
const uint8_t ADDRESSES[CHIPS] = {0x0C, 0x0D, 0x0E, 0x0F, 0x10, 0x0C, 0x0D, 0x0E, 0x0F, 0x10};
const uint8_t BUS_OF_CHIP[CHIPS] = {0, 0, 0, 0, 0, 1, 1, 1, 1, 1};  // second module on Wire1
const uint32_t PERIOD_US = 10000;             // 100 Hz
const int ENCODER_PIN = -1;                   // an analog ankle encoder, or -1 for none

Adafruit_MLX90393 chips[CHIPS];
float values[4 * CHIPS];
uint16_t seq = 0;
uint32_t next_us = 0;

void setup() {
  Serial.begin(115200);
  Wire.begin(); Wire.setClock(400000);
  Wire1.begin(); Wire1.setClock(400000);
  for (uint8_t k = 0; k < CHIPS; ++k) {
    chips[k].begin_I2C(ADDRESSES[k], BUS_OF_CHIP[k] ? &Wire1 : &Wire);
    chips[k].setGain(MLX90393_GAIN_1X);
    chips[k].setResolution(MLX90393_X, MLX90393_RES_17);
    chips[k].setResolution(MLX90393_Y, MLX90393_RES_17);
    chips[k].setResolution(MLX90393_Z, MLX90393_RES_16);
    chips[k].setOversampling(MLX90393_OSR_1);
    chips[k].setFilter(MLX90393_FILTER_2);
  }
  next_us = micros();
}

void loop() {
  if ((int32_t)(micros() - next_us) < 0) return;
  next_us += PERIOD_US;
  for (uint8_t k = 0; k < CHIPS; ++k) {
    float x = NAN, y = NAN, z = NAN;
    chips[k].readData(&x, &y, &z);  // a failed read leaves NaN: the host rejects the frame
    values[4 * k] = 25.0f;          // temperature: read it with readMeasurement(MLX90393_T) if needed
    values[4 * k + 1] = x; values[4 * k + 2] = y; values[4 * k + 3] = z;
  }
  float ankle_deg = ENCODER_PIN >= 0 ? (analogRead(ENCODER_PIN) - 512) * (180.0f / 1024.0f) : NAN;
  uint8_t payload[8 + 16 * CHIPS], packet[8 + 16 * CHIPS + ankle::HEADER_BYTES + ankle::CRC_BYTES];
  uint16_t n = ankle::sensor_payload(millis(), values, CHIPS, ankle_deg, payload);
  Serial.write(packet, ankle::encode(ankle::TYPE_SENSOR, seq++, payload, n, packet));
}
