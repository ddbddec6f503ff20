// The project's framed serial protocol (hardware/PROTOCOL.md), for the boards' firmware and
// for the host test that checks it against the shared vectors (test_vectors.txt).
//
//   0xA5 0x5A | type u8 | seq u16 LE | length u16 LE | payload | CRC-16/CCITT-FALSE u16 LE
//
// CRC over type..payload, polynomial 0x1021, initial value 0xFFFF, no reflection, no xor-out
// (Python: binascii.crc_hqx(data, 0xFFFF)). Plain C++ without the STL: it builds for AVR too.
// The decoder is the same algorithm as hardware/framed.py (FramedReader): byte-by-byte resync,
// per-type payload lengths, and fresh/duplicate/stale sequence numbers.
#pragma once
#include <stdint.h>
#include <string.h>

namespace ankle {

const uint8_t SYNC0 = 0xA5, SYNC1 = 0x5A;
const uint8_t TYPE_SENSOR = 1, TYPE_SERVO = 2, TYPE_ACK = 3, TYPE_HELLO = 4, TYPE_WELCOME = 5;
const uint16_t HEADER_BYTES = 7, CRC_BYTES = 2;
const uint16_t COMMAND_PAYLOAD_BYTES = 6;  // SERVO, ACK, HELLO and WELCOME
const uint8_t MAX_CHIPS = 32;
// A seq 1..SEQ_WINDOW-1 ahead of the last fresh one is new (framed.py says why it is small).
const uint16_t SEQ_WINDOW = 1024;

inline uint16_t sensor_payload_bytes(uint8_t chips) { return (uint16_t)(8 + 16 * chips); }

#ifdef __AVR__
}  // namespace ankle
#include <util/crc16.h>
namespace ankle {
// avr-libc's CCITT step (the same polynomial, MSB first): ~15x faster than the loop below,
// which took 1 of the streamer's 10 ms for a 177-byte packet
inline uint16_t crc16(const uint8_t* data, uint16_t n, uint16_t crc = 0xFFFF) {
  for (uint16_t i = 0; i < n; ++i) crc = _crc_xmodem_update(crc, data[i]);
  return crc;
}
#else
inline uint16_t crc16(const uint8_t* data, uint16_t n, uint16_t crc = 0xFFFF) {
  for (uint16_t i = 0; i < n; ++i) {
    crc ^= (uint16_t)data[i] << 8;
    for (uint8_t b = 0; b < 8; ++b) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
  }
  return crc;
}
#endif

inline void put_u16(uint8_t* p, uint16_t v) { p[0] = v & 0xFF; p[1] = v >> 8; }
// constant shifts: byte moves on the AVR (a loop over 8 * k shifted bit by bit, 0.7 ms a packet)
inline void put_u32(uint8_t* p, uint32_t v) { p[0] = v & 0xFF; p[1] = (v >> 8) & 0xFF; p[2] = (v >> 16) & 0xFF; p[3] = v >> 24; }
inline void put_f32(uint8_t* p, float v) { uint32_t u; memcpy(&u, &v, 4); put_u32(p, u); }
inline uint16_t get_u16(const uint8_t* p) { return (uint16_t)(p[0] | (p[1] << 8)); }
inline float get_f32(const uint8_t* p) {
  uint32_t u = (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
  float v; memcpy(&v, &u, 4); return v;
}

// Whether a packet of this type can have this payload length (sensor_chips 0: any 1..MAX_CHIPS).
inline bool length_allowed(uint8_t type, uint16_t n, uint8_t sensor_chips) {
  if (type >= TYPE_SERVO && type <= TYPE_WELCOME) return n == COMMAND_PAYLOAD_BYTES;
  if (type != TYPE_SENSOR) return false;
  if (sensor_chips) return n == sensor_payload_bytes(sensor_chips);
  return n >= 24 && (n - 8) % 16 == 0 && (n - 8) / 16 <= MAX_CHIPS;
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
  return sensor_payload_bytes(chips);
}

inline uint16_t ack_payload(uint16_t command_seq, float applied_deg, uint8_t* out) {
  put_u16(out, command_seq); put_f32(out + 2, applied_deg);
  return COMMAND_PAYLOAD_BYTES;
}

// HELLO (host -> board): u32 nonce, u16 0. WELCOME (board -> host): u32 the HELLO's nonce, u16
// the seq the new count follows. The nonce is the HELLO payload's first four bytes, copied.
inline uint16_t welcome_payload(const uint8_t* hello, uint16_t seq, uint8_t* out) {
  memcpy(out, hello, 4); put_u16(out + 4, seq);
  return COMMAND_PAYLOAD_BYTES;
}

// Everything a decoder accepted and refused, by cause (as FramedCounters in framed.py).
struct Counters {
  uint32_t packets = 0, fresh = 0, duplicates = 0, stale = 0;
  uint32_t crc_errors = 0, overlapped = 0, bad_lengths = 0, unknown_types = 0, skipped = 0, lost = 0;
};

// Stream decoder of packets of at most CAPACITY bytes (longer ones are refused at the header);
// it buffers up to twice that, to check a packet that starts inside a candidate (a servo board
// needs 30 bytes of RAM for it). Use:
//   decoder.push(byte); while (decoder.poll()) { use type, seq, fresh, length, payload() }
// A refused candidate (unknown type, a length its type cannot have, a failed CRC) costs one
// byte: the search resumes at the next buffered byte, so a packet inside it is still found.
// A candidate with a good CRC is refused too when a packet with a good CRC starts inside it.
// A returned packet's last byte, when it is 0xA5, stays as the next packet's possible first
// sync byte (framed.py: a packet cut by that byte is completed by the next packet's first).
template <uint16_t CAPACITY>
struct Decoder {
  uint8_t buf[2 * CAPACITY];
  uint16_t have = 0, frame = 0;  // frame: bytes of the packet the last poll() returned
  bool kept = false, shared = false;  // its last byte stays (0xA5); the buffer starts with one
  uint8_t sensor_chips;          // the one SENSOR length accepted (0: any)
  uint8_t type = 0; uint16_t seq = 0, length = 0; bool fresh = false;
  uint16_t last_seq[6] = {0, 0, 0, 0, 0, 0};
  bool known_seq[6] = {false, false, false, false, false, false};
  Counters counters;

  explicit Decoder(uint8_t chips = 0) : sensor_chips(chips) {}
  const uint8_t* payload() const { return buf + HEADER_BYTES; }

  void push(uint8_t byte) {
    if (frame) drop(frame, false);
    if (have == 2 * CAPACITY) drop(1, true);  // only if the caller skipped poll(): cannot happen otherwise
    buf[have++] = byte;
  }

  // The next complete packet with a good CRC in what was pushed (true), or false: need more.
  bool poll() {
    if (frame) drop(frame, false);
    while (have > 0) {
      if (buf[0] != SYNC0) { drop(1, true); continue; }
      if (have < 2) return false;
      if (buf[1] != SYNC1) { drop(1, true); continue; }
      if (have < 3) return false;
      if (buf[2] < TYPE_SENSOR || buf[2] > TYPE_WELCOME) { ++counters.unknown_types; drop(1, true); continue; }
      if (have < HEADER_BYTES) return false;
      uint16_t n = get_u16(buf + 5);
      if (!allowed(buf[2], n)) {
        ++counters.bad_lengths; drop(1, true); continue;
      }
      uint16_t total = (uint16_t)(HEADER_BYTES + n + CRC_BYTES);
      if (have < total) return false;
      if (!crc_ok(0, n)) { ++counters.crc_errors; drop(1, true); continue; }
      int8_t inner = inner_packet(total);
      if (inner < 0) return false;  // need more bytes to know
      if (inner) { ++counters.overlapped; drop(1, true); continue; }
      // a last byte 0xA5 may also be the next packet's first sync byte (this one was cut by
      // a byte that byte replaced): it stays in the buffer for the search
      kept = buf[total - 1] == SYNC0;
      type = buf[2]; seq = get_u16(buf + 3); length = n; frame = (uint16_t)(total - kept);
      fresh = count();
      return true;
    }
    return false;
  }

  // A new count for a type from a handshake: the next fresh packet is 1..SEQ_WINDOW-1 after s.
  // Nothing else forgets a count (not a timeout), so nothing replayed after one is fresh.
  void resync(uint8_t t, uint16_t s) { known_seq[t] = true; last_seq[t] = s; }

 private:
  bool allowed(uint8_t t, uint16_t n) const {
    return length_allowed(t, n, sensor_chips) && n <= CAPACITY - HEADER_BYTES - CRC_BYTES;
  }

  bool crc_ok(uint16_t at, uint16_t n) const {
    return get_u16(buf + at + HEADER_BYTES + n) == crc16(buf + at + 2, (uint16_t)(HEADER_BYTES - 2 + n));
  }

  // Whether a packet with a good CRC starts inside the candidate of `total` bytes at buf[0]
  // (both sync bytes inside it): 1, 0, or -1 if not known until more bytes come. A false
  // header that passes the CRC by chance then yields to the real packet it covers.
  int8_t inner_packet(uint16_t total) const {
    for (uint16_t at = 1; at + 1 < total; ++at) {
      if (buf[at] != SYNC0 || buf[at + 1] != SYNC1) continue;
      if (have < at + HEADER_BYTES) return -1;
      uint16_t n = get_u16(buf + at + 5);
      if (!allowed(buf[at + 2], n)) continue;
      if (have < at + HEADER_BYTES + n + CRC_BYTES) return -1;
      if (crc_ok(at, n)) return 1;
    }
    return 0;
  }

  // skipped: refused bytes (counted, less a packet's shared last byte); else the packet poll()
  // returned, whose shared last byte (kept) starts the buffer
  void drop(uint16_t n, bool skipped) {
    memmove(buf, buf + n, have - n);
    have = (uint16_t)(have - n);
    if (skipped) { counters.skipped += n - shared; shared = 0; } else { frame = 0; shared = kept; }
  }

  bool count() {
    ++counters.packets;
    if (known_seq[type]) {
      uint16_t ahead = (uint16_t)(seq - last_seq[type]);
      if (ahead == 0) { ++counters.duplicates; return false; }
      if (ahead >= SEQ_WINDOW) { ++counters.stale; return false; }
      counters.lost += ahead - 1u;
    }
    known_seq[type] = true; last_seq[type] = seq;
    ++counters.fresh;
    return true;
  }
};

}  // namespace ankle
