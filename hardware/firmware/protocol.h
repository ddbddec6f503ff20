// The project's framed serial protocol (hardware/PROTOCOL.md), for the boards' firmware and
// for the host test that checks it against the shared vectors (test_vectors.txt).
//
//   0xA5 0x5A | type u8 | seq u16 LE | length u16 LE | payload | CRC-16/CCITT-FALSE u16 LE
//
// CRC over type..payload, polynomial 0x1021, initial value 0xFFFF, no reflection, no xor-out
// (Python: binascii.crc_hqx(data, 0xFFFF)). Plain C++ without the STL: it builds for AVR too.
#pragma once
#include <stdint.h>
#include <string.h>

namespace ankle {

const uint8_t SYNC0 = 0xA5, SYNC1 = 0x5A;
const uint8_t TYPE_SENSOR = 1, TYPE_SERVO = 2, TYPE_ACK = 3;
const uint16_t MAX_PAYLOAD = 1024;
const uint16_t HEADER_BYTES = 7, CRC_BYTES = 2;

inline uint16_t crc16(const uint8_t* data, uint16_t n, uint16_t crc = 0xFFFF) {
  for (uint16_t i = 0; i < n; ++i) {
    crc ^= (uint16_t)data[i] << 8;
    for (uint8_t b = 0; b < 8; ++b) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
  }
  return crc;
}

inline void put_u16(uint8_t* p, uint16_t v) { p[0] = v & 0xFF; p[1] = v >> 8; }
inline void put_u32(uint8_t* p, uint32_t v) { for (int k = 0; k < 4; ++k) p[k] = (v >> (8 * k)) & 0xFF; }
inline void put_f32(uint8_t* p, float v) { uint32_t u; memcpy(&u, &v, 4); put_u32(p, u); }
inline uint16_t get_u16(const uint8_t* p) { return (uint16_t)(p[0] | (p[1] << 8)); }
inline float get_f32(const uint8_t* p) {
  uint32_t u = (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
  float v; memcpy(&v, &u, 4); return v;
}

// Write one packet into out (room for HEADER_BYTES + n + CRC_BYTES); returns its length.
inline uint16_t encode(uint8_t type, uint16_t seq, const uint8_t* payload, uint16_t n, uint8_t* out) {
  out[0] = SYNC0; out[1] = SYNC1; out[2] = type;
  put_u16(out + 3, seq); put_u16(out + 5, n);
  memcpy(out + HEADER_BYTES, payload, n);
  put_u16(out + HEADER_BYTES + n, crc16(out + 2, (uint16_t)(HEADER_BYTES - 2 + n)));
  return (uint16_t)(HEADER_BYTES + n + CRC_BYTES);
}

// Sensor payload: u32 board time ms, chips x {t, x, y, z} float32, float32 ankle angle (NaN: none).
inline uint16_t sensor_payload(uint32_t time_ms, const float* values, uint8_t chips, float ankle_deg, uint8_t* out) {
  put_u32(out, time_ms);
  for (uint16_t k = 0; k < 4u * chips; ++k) put_f32(out + 4 + 4 * k, values[k]);
  put_f32(out + 4 + 16 * chips, ankle_deg);
  return (uint16_t)(8 + 16 * chips);
}

inline uint16_t ack_payload(uint16_t command_seq, float applied_deg, uint8_t* out) {
  put_u16(out, command_seq); put_f32(out + 2, applied_deg);
  return 6;
}

// Byte-at-a-time decoder: feed() returns true when a packet with a good CRC is complete.
struct Decoder {
  uint8_t buf[HEADER_BYTES + MAX_PAYLOAD + CRC_BYTES];
  uint16_t have = 0, need = HEADER_BYTES;
  uint32_t crc_errors = 0, skipped = 0;
  uint8_t type = 0; uint16_t seq = 0, length = 0;
  const uint8_t* payload() const { return buf + HEADER_BYTES; }

  bool feed(uint8_t byte) {
    if (have == 0 && byte != SYNC0) { ++skipped; return false; }
    if (have == 1 && byte != SYNC1) { have = 0; ++skipped; return feed(byte); }
    buf[have++] = byte;
    if (have == HEADER_BYTES) {
      length = get_u16(buf + 5);
      if (length > MAX_PAYLOAD) { have = 0; ++skipped; return false; }
      need = (uint16_t)(HEADER_BYTES + length + CRC_BYTES);
    }
    if (have < HEADER_BYTES || have < need) return false;
    have = 0; need = HEADER_BYTES;
    if (get_u16(buf + HEADER_BYTES + length) != crc16(buf + 2, (uint16_t)(HEADER_BYTES - 2 + length))) {
      ++crc_errors;
      return false;
    }
    type = buf[2]; seq = get_u16(buf + 3);
    return true;
  }
};

}  // namespace ankle
