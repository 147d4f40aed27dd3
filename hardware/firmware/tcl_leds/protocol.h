// Serial protocol of the TCL LED board, version 1 — the C side of gridswarm/hardware/protocol.py.
//
// A frame on the wire is COBS(body) followed by one 0x00 byte, so a receiver resynchronises at the next zero
// whatever garbage came before. body = version u8 | type u8 | payload | crc16 (little-endian), where crc16 is
// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over version, type and payload. Numbers are little-endian;
// floats are IEEE-754 binary32 (the AVR's double). hardware/README.md lists every field.
#pragma once
#include <stdint.h>
#include <string.h>
#include <util/crc16.h>

#define PROTO_VERSION 1
#define PROTO_MAX_BODY 96  // decoded body bytes, crc included
#define PROTO_MAX_WIRE (PROTO_MAX_BODY + PROTO_MAX_BODY / 254 + 2)

// frame types, board -> host
#define T_REPORT 0x01
#define T_HELLO 0x02
#define T_ACK 0x03
// frame types, host -> board
#define T_SET 0x10
#define T_QUERY 0x11

// SET parameters
#define P_ALPHA 1    // rad: phase step between successive LEDs in de-synchronized mode
#define P_W 2        // 1/s of board time: consensus weight of (3.14)
#define P_MODE 3     // 0 random, 1 synchronized, 2 de-synchronized, 3 the thesis timeline
#define P_SCALE 4    // board seconds per wall second
#define P_FREF 5     // Hz: frequency reference as one more consensus neighbour; 0 = none
#define P_READING 6  // 0 literal phase 2*pi*f(t)*t + alpha, 1 integrated phase
#define P_DUTY 7     // ON fraction of a cycle; sets the bias s0 of (3.15)
#define P_TIME 8     // board seconds: set the board clock (restarts the timeline at 0)

// ACK status
#define A_OK 0
#define A_UNKNOWN 1
#define A_RANGE 2

static inline uint16_t proto_crc(const uint8_t *p, uint8_t n) {
  uint16_t crc = 0xFFFF;
  while (n--) crc = _crc_xmodem_update(crc, *p++);
  return crc;
}

// COBS-encode n bytes of src into dst (room for n + n/254 + 1); returns the encoded length (no delimiter).
static inline uint8_t cobs_encode(const uint8_t *src, uint8_t n, uint8_t *dst) {
  uint8_t code_at = 0, out = 1, code = 1;
  for (uint8_t i = 0; i < n; i++) {
    if (src[i] == 0) {
      dst[code_at] = code;
      code_at = out++;
      code = 1;
    } else {
      dst[out++] = src[i];
      if (++code == 0xFF) {
        dst[code_at] = code;
        code_at = out++;
        code = 1;
      }
    }
  }
  dst[code_at] = code;
  return out;
}

// COBS-decode n bytes in place; returns the decoded length, or -1 if the bytes are not valid COBS.
static inline int16_t cobs_decode(uint8_t *buf, uint8_t n) {
  uint8_t in = 0, out = 0;
  while (in < n) {
    uint8_t code = buf[in++];
    if (code == 0 || in + code - 1 > n) return -1;
    for (uint8_t k = 1; k < code; k++) buf[out++] = buf[in++];
    if (code != 0xFF && in < n) buf[out++] = 0;
  }
  return out;
}

// A little-endian body under construction.
struct Writer {
  uint8_t buf[PROTO_MAX_BODY];
  uint8_t n;
  void begin(uint8_t type) {
    buf[0] = PROTO_VERSION;
    buf[1] = type;
    n = 2;
  }
  void u8(uint8_t v) { buf[n++] = v; }
  void u16(uint16_t v) {
    u8(v & 0xFF);
    u8(v >> 8);
  }
  void u32(uint32_t v) {
    u16(v & 0xFFFF);
    u16(v >> 16);
  }
  void f32(float v) {
    uint32_t bits;
    memcpy(&bits, &v, 4);
    u32(bits);
  }
  // Appends the crc and COBS-encodes the body into wire (PROTO_MAX_WIRE bytes); returns bytes to send.
  uint8_t finish(uint8_t *wire) {
    uint16_t crc = proto_crc(buf, n);
    u16(crc);
    uint8_t len = cobs_encode(buf, n, wire);
    wire[len++] = 0;
    return len;
  }
};
