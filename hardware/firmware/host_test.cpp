// Host-side check of protocol.h against the shared vectors (built and run by
// tests/test_firmware.py with g++): every `packet` line is encoded byte for byte and decoded
// back (and refused with one bit flipped); every `stream` line is decoded byte by byte and must
// give exactly the listed type:seq:fresh packets. With --soak it decodes stdin byte by byte
// instead and prints one `type:seq:fresh` line per packet (tests/test_soak.py).
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>
#include "protocol.h"

typedef ankle::Decoder<ankle::HEADER_BYTES + 8 + 16 * ankle::MAX_CHIPS + ankle::CRC_BYTES> HostDecoder;

static std::vector<uint8_t> unhex(const std::string& s) {
  std::vector<uint8_t> out;
  for (size_t i = 0; i + 1 < s.size(); i += 2) out.push_back((uint8_t)strtol(s.substr(i, 2).c_str(), nullptr, 16));
  return out;
}

static std::string decode(const std::vector<uint8_t>& stream, uint8_t chips) {
  HostDecoder d(chips);
  std::string out;
  for (uint8_t b : stream) {
    d.push(b);
    while (d.poll()) {
      if (!out.empty()) out += ",";
      out += std::to_string(d.type) + ":" + std::to_string(d.seq) + ":" + (d.fresh ? "1" : "0");
    }
  }
  return out.empty() ? "-" : out;
}

static bool check_packet(const std::string& kind, unsigned seq, const std::string& payload_hex, const std::string& packet_hex) {
  const char* names[] = {"sensor", "servo", "ack", "hello", "welcome"};
  uint8_t type = 0;
  for (uint8_t k = 0; k < 5; ++k) if (kind == names[k]) type = (uint8_t)(k + 1);
  std::vector<uint8_t> payload = unhex(payload_hex), expected = unhex(packet_hex);
  std::vector<uint8_t> out(payload.size() + 16);
  uint16_t n = ankle::encode(type, (uint16_t)seq, payload.data(), (uint16_t)payload.size(), out.data());
  bool same = n == expected.size() && memcmp(out.data(), expected.data(), n) == 0;
  HostDecoder d;
  bool round = false;
  for (uint8_t b : expected) {
    d.push(b);
    while (d.poll())
      round = d.type == type && d.seq == seq && d.fresh && d.length == payload.size() &&
              memcmp(d.payload(), payload.data(), payload.size()) == 0;
  }
  std::vector<uint8_t> flipped = expected;  // one bit flipped: the decoder must refuse it
  flipped[flipped.size() / 2] ^= 0x10;
  HostDecoder e;
  bool accepted = false;
  for (uint8_t b : flipped) { e.push(b); while (e.poll()) accepted = true; }
  return same && round && !accepted;
}

static int soak() {
  HostDecoder d;
  int c;
  while ((c = getchar()) != EOF) {
    d.push((uint8_t)c);
    while (d.poll()) printf("%u:%u:%d\n", d.type, d.seq, d.fresh ? 1 : 0);
  }
  return 0;
}

int main(int argc, char** argv) {
  if (argc == 2 && std::string(argv[1]) == "--soak") return soak();
  if (argc != 2) { fprintf(stderr, "usage: host_test VECTORS | host_test --soak < STREAM\n"); return 2; }
  FILE* f = fopen(argv[1], "r");
  if (!f) { fprintf(stderr, "cannot open %s\n", argv[1]); return 2; }
  std::string text;
  char chunk[4096];
  size_t got;
  while ((got = fread(chunk, 1, sizeof chunk, f)) > 0) text.append(chunk, got);
  fclose(f);
  std::istringstream lines(text);
  std::string line;
  int packets = 0, streams = 0, failed = 0;
  while (std::getline(lines, line)) {
    std::istringstream fields(line);
    std::string tag, a, b, c, e;
    if (!(fields >> tag >> a >> b >> c >> e) || tag[0] == '#') continue;
    if (tag == "packet") {
      ++packets;
      if (!check_packet(a, (unsigned)strtoul(b.c_str(), nullptr, 10), c, e)) { ++failed; fprintf(stderr, "packet %s %s failed\n", a.c_str(), b.c_str()); }
    } else if (tag == "stream") {
      ++streams;
      std::string decoded = decode(unhex(c), b == "-" ? 0 : (uint8_t)atoi(b.c_str()));
      if (decoded != e) { ++failed; fprintf(stderr, "stream %s: decoded %s, expected %s\n", a.c_str(), decoded.c_str(), e.c_str()); }
    }
  }
  printf("%d packets and %d streams checked, %d failed\n", packets, streams, failed);
  return failed ? 1 : (packets && streams ? 0 : 3);
}
