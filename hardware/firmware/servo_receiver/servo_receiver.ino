// Servo receiver (Arduino Uno, ATmega328P): takes the project's framed SERVO packets
// (protocol.h) over USB serial and drives the damper's micro servo on pin 9; acknowledges every
// command it applies with the angle applied.
// Safety on the board itself: commands are clamped to the travel and NaN means the safe angle;
// nothing is applied before a handshake (a HELLO answered by a WELCOME with the base of a new
// count: the host's next commands are base + 1, ...), so nothing replayed after a reset is;
// a duplicated or older sequence number is refused (not applied, not acknowledged), so a
// replayed or reordered command neither moves the servo nor counts as a sign of life; when no
// fresh command has come for COMMAND_TIMEOUT_MS the servo goes to SAFE_ANGLE_DEG and the count
// is kept (a command replayed after the pause is stale; a restarted host shakes hands again).
// A HELLO offers a base half a sequence circle from the session's count; the session keeps its
// count until a command continues the base, so a replayed HELLO changes nothing.
// The pulse comes from Timer1 (0.5 us ticks, 50 Hz frame): its compare interrupt sets and
// clears pin 9, so the width is exact to the tick; 1000..2000 us spans the travel, 1500 us is
// the centre.
#include <Arduino.h>
#include "../protocol.h"

const float TRAVEL_DEG = 120.0f;        // servo.travel_deg: -60..+60 deg about the centre
const float SAFE_ANGLE_DEG = 0.0f;      // the servo angle of hardware.safety.safe_damper_deg
const uint32_t COMMAND_TIMEOUT_MS = 100;
const uint16_t CENTRE_US = 1500, SPAN_US = 1000, FRAME_US = 20000;

ankle::Decoder<ankle::HEADER_BYTES + ankle::COMMAND_PAYLOAD_BYTES + ankle::CRC_BYTES> decoder;
uint32_t last_command_ms = 0;
bool commanded = false;  // a fresh command came within the timeout
bool session = false;    // a handshake started a count since power-up
bool offered = false;    // a WELCOME offered `base`, which no command has continued yet
uint16_t base = 0;
uint16_t session_seq = 0;  // the session's last applied seq
float applied_deg = SAFE_ANGLE_DEG;

const uint16_t FRAME_TICKS = 2 * FRAME_US;
volatile uint16_t pulse_ticks = 2 * CENTRE_US;  // the next pulse's width, set by apply()

// Timer1 in CTC mode (TOP = OCR1A), prescaler 8: 0.5 us ticks. Each compare match ends one
// phase of the frame and starts the next: the pulse (pin high) then the rest of the 20 ms.
ISR(TIMER1_COMPA_vect) {
  static uint16_t width = 2 * CENTRE_US;
  if (PORTB & _BV(PB1)) {
    PORTB &= ~_BV(PB1);
    OCR1A = FRAME_TICKS - width - 1;
  } else {
    PORTB |= _BV(PB1);
    width = pulse_ticks;
    OCR1A = width - 1;
  }
}

void servo_begin() {
  DDRB |= _BV(PB1);  // pin 9
  PORTB &= ~_BV(PB1);
  TCCR1A = 0;
  TCCR1B = _BV(WGM12) | _BV(CS11);
  OCR1A = 2 * 1000;  // the first pulse starts 1 ms after boot
  TIMSK1 = _BV(OCIE1A);
}

void apply(float angle_deg) {
  if (!(angle_deg == angle_deg)) angle_deg = SAFE_ANGLE_DEG;  // NaN
  const float half = 0.5f * TRAVEL_DEG;
  if (angle_deg < -half) angle_deg = -half;
  if (angle_deg > half) angle_deg = half;
  applied_deg = angle_deg;
  uint16_t ticks = (uint16_t)(2.0f * (CENTRE_US + SPAN_US * angle_deg / TRAVEL_DEG) + 0.5f);
  noInterrupts();  // a 16-bit variable the interrupt reads: written whole, used from the next pulse
  pulse_ticks = ticks;
  interrupts();
}

void acknowledge(uint16_t seq) {
  uint8_t payload[ankle::COMMAND_PAYLOAD_BYTES];
  uint8_t packet[ankle::HEADER_BYTES + ankle::COMMAND_PAYLOAD_BYTES + ankle::CRC_BYTES];
  uint16_t n = ankle::ack_payload(seq, applied_deg, payload);
  Serial.write(packet, ankle::encode(ankle::TYPE_ACK, seq, payload, n, packet));
}

// A HELLO: offer a new count's base (far from the session's; at power-up from the free-running
// timer and the time, which differ from boot to boot with the host's timing) in a WELCOME.
void welcome(const uint8_t* hello) {
  base = session ? (uint16_t)(session_seq + 32768u) : (uint16_t)(TCNT1 ^ (uint16_t)micros() ^ (millis() << 5));
  offered = true;
  uint8_t payload[ankle::COMMAND_PAYLOAD_BYTES];
  uint8_t packet[ankle::HEADER_BYTES + ankle::COMMAND_PAYLOAD_BYTES + ankle::CRC_BYTES];
  uint16_t n = ankle::welcome_payload(hello, base, payload);
  Serial.write(packet, ankle::encode(ankle::TYPE_WELCOME, 0, payload, n, packet));
}

// Whether a command continues the offered base (a new session) or the session's own count.
bool command_fresh() {
  uint16_t ahead = (uint16_t)(decoder.seq - base);
  if (offered && ahead > 0 && ahead < ankle::SEQ_WINDOW) {
    decoder.resync(ankle::TYPE_SERVO, decoder.seq);
    session = true;
    offered = false;
    return true;
  }
  return session && decoder.fresh;
}

void setup() {
  Serial.begin(115200);
  servo_begin();
  apply(SAFE_ANGLE_DEG);
}

void loop() {
  while (Serial.available() > 0) {
    decoder.push((uint8_t)Serial.read());
    while (decoder.poll()) {
      if (decoder.type == ankle::TYPE_HELLO) welcome(decoder.payload());
      if (decoder.type != ankle::TYPE_SERVO || !command_fresh()) continue;
      session_seq = decoder.seq;
      apply(ankle::get_f32(decoder.payload()));
      last_command_ms = millis();
      commanded = true;
      acknowledge(decoder.seq);
    }
  }
  if (commanded && millis() - last_command_ms > COMMAND_TIMEOUT_MS) {
    apply(SAFE_ANGLE_DEG);  // the count is kept
    commanded = false;
  }
}
