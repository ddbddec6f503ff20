// Servo receiver: takes the project's framed SERVO packets (protocol.h) over USB serial and
// drives the damper's micro servo; acknowledges every command with the angle applied.
// Safety on the board itself: commands are clamped to the travel, and when no valid command
// has come for COMMAND_TIMEOUT_MS the servo goes to SAFE_ANGLE_DEG until commands resume.
#include <Servo.h>
#include "../protocol.h"

const uint8_t SERVO_PIN = 9;
const float TRAVEL_DEG = 120.0f;        // servo.travel_deg: -60..+60 deg about the centre
const float SAFE_ANGLE_DEG = 0.0f;      // the servo angle of hardware.safety.safe_damper_deg
const uint32_t COMMAND_TIMEOUT_MS = 100;

Servo servo;
ankle::Decoder decoder;
uint32_t last_command_ms = 0;
float applied_deg = SAFE_ANGLE_DEG;

void apply(float angle_deg) {
  if (!(angle_deg == angle_deg)) angle_deg = SAFE_ANGLE_DEG;  // NaN
  float half = 0.5f * TRAVEL_DEG;
  if (angle_deg < -half) angle_deg = -half;
  if (angle_deg > half) angle_deg = half;
  applied_deg = angle_deg;
  // 1000..2000 us spans the travel, 1500 us is the centre
  servo.writeMicroseconds((int)(1500.0f + 1000.0f * angle_deg / TRAVEL_DEG));
}

void setup() {
  Serial.begin(115200);
  servo.attach(SERVO_PIN, 1000, 2000);
  apply(SAFE_ANGLE_DEG);
}

void loop() {
  while (Serial.available() > 0) {
    if (decoder.feed((uint8_t)Serial.read()) && decoder.type == ankle::TYPE_SERVO && decoder.length == 6) {
      apply(ankle::get_f32(decoder.payload()));
      last_command_ms = millis();
      uint8_t payload[6], packet[6 + ankle::HEADER_BYTES + ankle::CRC_BYTES];
      uint16_t n = ankle::ack_payload(decoder.seq, applied_deg, payload);
      Serial.write(packet, ankle::encode(ankle::TYPE_ACK, decoder.seq, payload, n, packet));
    }
  }
  if (millis() - last_command_ms > COMMAND_TIMEOUT_MS && applied_deg != SAFE_ANGLE_DEG) {
    apply(SAFE_ANGLE_DEG);
  }
}
