// Host-side check of protocol.h against the shared vectors (built and run by
// tests/test_firmware.py with g++). Each vector line: kind seq payload_hex packet_hex.
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>
#include "protocol.h"

static std::vector<uint8_t> unhex(const std::string& s) {
  std::vector<uint8_t> out;
  for (size_t i = 0; i + 1 < s.size(); i += 2) out.push_back((uint8_t)strtol(s.substr(i, 2).c_str(), nullptr, 16));
  return out;
}

int main(int argc, char** argv) {
  if (argc != 2) { fprintf(stderr, "usage: host_test VECTORS\n"); return 2; }
  FILE* f = fopen(argv[1], "r");
  if (!f) { fprintf(stderr, "cannot open %s\n", argv[1]); return 2; }
  static char line[9000], kind[32], payload_hex[4096], packet_hex[4200];
  unsigned seq;
  int checked = 0, failed = 0;
  while (fgets(line, sizeof line, f)) {
    if (line[0] == '#' || sscanf(line, "%31s %u %4095s %4199s", kind, &seq, payload_hex, packet_hex) != 4) continue;
    uint8_t type = std::string(kind) == "sensor" ? ankle::TYPE_SENSOR : std::string(kind) == "servo" ? ankle::TYPE_SERVO : ankle::TYPE_ACK;
    std::vector<uint8_t> payload = std::string(payload_hex) == "-" ? std::vector<uint8_t>() : unhex(payload_hex);
    std::vector<uint8_t> expected = unhex(packet_hex);
    std::vector<uint8_t> out(payload.size() + 16);
    uint16_t n = ankle::encode(type, (uint16_t)seq, payload.data(), (uint16_t)payload.size(), out.data());
    bool same = n == expected.size() && memcmp(out.data(), expected.data(), n) == 0;
    ankle::Decoder d;
    bool decoded = false;
    for (uint8_t b : expected) decoded = d.feed(b) || decoded;
    bool round = decoded && d.type == type && d.seq == seq && d.length == payload.size() &&
                 memcmp(d.payload(), payload.data(), payload.size()) == 0;
    std::vector<uint8_t> flipped = expected;  // one bit flipped: the decoder must refuse it
    flipped[flipped.size() / 2] ^= 0x10;
    ankle::Decoder e;
    bool accepted = false;
    for (uint8_t b : flipped) accepted = e.feed(b) || accepted;
    if (!same || !round || accepted) { ++failed; fprintf(stderr, "vector %d (%s %u) failed\n", checked, kind, seq); }
    ++checked;
  }
  fclose(f);
  printf("%d vectors checked, %d failed\n", checked, failed);
  return failed ? 1 : (checked ? 0 : 3);
}
