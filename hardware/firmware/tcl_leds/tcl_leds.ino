// Four LEDs standing in for TCLs, running the distributed averaging model of thesis §3.4 on an Arduino Uno
// (ATmega328P, 16 MHz) — the hardware run of §3.5.4, Figures 3.22-3.26.
//
// Per LED i (board time t in board seconds; one board second stands for one hour of TCL time):
//   df_i/dt = W * sum_{j != i} (f_j - f_i)                         (3.14), all-to-all over the 4 LEDs
//   s_i     = H(sin(2*pi*f_i*t + alpha_i) - s0),  s0 = sin((pi - T_ON)/2),  T_ON = 2*pi*duty   (3.15)
//   dT_i/dt = -(T_i - T_a + s_i*P*R) / (R*C)                          (3.15, Table 3.1)
// The consensus is linear, so each step applies its exact solution (deviations from the mean decay by
// exp(-W*N*dt)): stable at any W. The phase is read literally as 2*pi*f_i(t)*t (the reading under which
// frequency consensus also aligns phases, as Fig 3.25 shows); P_READING = 1 integrates 2*pi*f_i instead.
// Modes: random (natural frequencies, random offsets, no control), synchronized (consensus, alpha_i = 0),
// de-synchronized (consensus, alpha_i = i*alpha), and the thesis timeline (random until 6.25 s,
// synchronized until 12 s, de-synchronized after). The serial protocol is in protocol.h.
#include <Arduino.h>
#include <avr/sleep.h>
#include <math.h>

#include "protocol.h"

#define FW_MAJOR 1
#define FW_MINOR 0
#define N_LED 4
#define STEP_US 4000UL   // one model step per 4 ms of wall time
#define REPORT_MS 50UL   // one report per 50 ms of wall time
#define F_NOM 0.686f     // Hz: natural frequency of Table 3.1's TCL, 4.31 rad/h, at one board second per hour
#define F_SPREAD 0.2f    // natural frequencies within F_NOM * (1 +- F_SPREAD)
#define SEED 20240611UL  // of the natural frequencies and the random offsets
#define T_SYNC 6.25f     // s: timeline, random -> synchronized (thesis §3.5.4.2)
#define T_DESYNC 12.0f   // s: timeline, synchronized -> de-synchronized
// Table 3.1: ambient 32 C, R 2 C/kW, C 10 kWh/C, P 14 kW; set point 20 C
#define TEMP_AMB 32.0f
#define TEMP_SET 20.0f
#define PR 28.0f
#define RC 20.0f

enum Mode : uint8_t { RANDOM = 0, SYNCHRONIZED = 1, DESYNCHRONIZED = 2, TIMELINE = 3 };

static const uint8_t LED_PIN[N_LED] = {8, 9, 10, 11};  // PB0..PB3

struct Config {
  float alpha = M_PI / 2;
  float w = 1.0f;
  float scale = 1.0f;
  float f_ref = 0.0f;
  float duty = 0.429f;
  uint8_t mode = TIMELINE;
  uint8_t reading = 0;
} cfg;

struct Led {
  float f0, off0;  // natural frequency (Hz), random offset (rad)
  float f, psi, theta, T;
  uint8_t s;
} led[N_LED];

static uint64_t t_us = 0;  // board clock, microseconds of board time
static uint16_t report_seq = 0, rx_ok = 0, rx_bad = 0;
static uint8_t rx_buf[PROTO_MAX_WIRE], rx_n = 0, wire[PROTO_MAX_WIRE];
static uint32_t lcg = SEED;

static float uniform() {  // [0, 1), Numerical Recipes LCG: deterministic across builds
  lcg = lcg * 1664525UL + 1013904223UL;
  return (lcg >> 8) * (1.0f / 16777216.0f);
}

static float board_s() { return t_us * 1e-6f; }

static uint8_t effective_mode() {
  if (cfg.mode != TIMELINE) return cfg.mode;
  float t = board_s();
  return t < T_SYNC ? RANDOM : (t < T_DESYNC ? SYNCHRONIZED : DESYNCHRONIZED);
}

static void init_leds() {
  // Stratified draws keep the four natural frequencies apart: LED k takes one quarter of the band.
  uint8_t order[N_LED] = {0, 1, 2, 3};
  for (uint8_t i = N_LED - 1; i > 0; i--) {
    uint8_t j = (uint8_t)(uniform() * (i + 1));
    uint8_t tmp = order[i];
    order[i] = order[j];
    order[j] = tmp;
  }
  for (uint8_t i = 0; i < N_LED; i++) {
    float u = (order[i] + uniform()) / N_LED * 2.0f - 1.0f;
    led[i].f0 = led[i].f = F_NOM * (1.0f + F_SPREAD * u);
    led[i].off0 = 2.0f * M_PI * uniform();
    led[i].psi = 0.0f;
    led[i].T = TEMP_SET;
  }
}

// Per-step constants, recomputed when a parameter changes (expf and sinf cost ~2000 cycles each on the AVR).
static struct {
  float dt, s0, t_decay, f_decay, mean_decay;
} k;

static void recompute() {
  k.dt = STEP_US * 1e-6f * cfg.scale;
  k.s0 = sinf((M_PI - 2.0f * M_PI * cfg.duty) / 2.0f);
  k.t_decay = expf(-k.dt / RC);
  // With a reference the mean relaxes to f_ref at rate W and deviations at W*(N+1), else W*N (exact).
  k.f_decay = expf(-cfg.w * (cfg.f_ref > 0 ? N_LED + 1 : N_LED) * k.dt);
  k.mean_decay = expf(-cfg.w * k.dt);
}

// One step of k.dt board seconds (evaluation order: frequencies, phases and switching, temperatures).
static uint8_t step_mode = TIMELINE;  // mode and alpha of the last step: a report describes one consistent step
static float step_alpha = 0;

static void step() {
  uint8_t mode = step_mode = effective_mode();
  step_alpha = cfg.alpha;
  if (mode == RANDOM) {
    for (uint8_t i = 0; i < N_LED; i++) led[i].f = led[i].f0;  // no control: natural frequencies
  } else {
    float mean = 0;
    for (uint8_t i = 0; i < N_LED; i++) mean += led[i].f / N_LED;
    float target = cfg.f_ref > 0 ? cfg.f_ref + (mean - cfg.f_ref) * k.mean_decay : mean;
    for (uint8_t i = 0; i < N_LED; i++) led[i].f = target + (led[i].f - mean) * k.f_decay;
  }
  t_us += (uint64_t)(k.dt * 1e6f + 0.5f);
  float t = board_s();
  for (uint8_t i = 0; i < N_LED; i++) {
    Led &l = led[i];
    float off = mode == RANDOM ? l.off0 : (mode == SYNCHRONIZED ? 0.0f : i * cfg.alpha);
    l.psi += 2.0f * M_PI * l.f * k.dt;  // integrated in either reading, so switching readings keeps history
    if (l.psi >= 2.0f * M_PI) l.psi = fmodf(l.psi, 2.0f * M_PI);
    float cycles = l.f * t;
    float base = cfg.reading ? l.psi : 2.0f * M_PI * (cycles - floorf(cycles));
    l.theta = fmodf(base + off + 4.0f * M_PI, 2.0f * M_PI);
    l.s = sinf(l.theta) - k.s0 >= 0.0f;
    float t_inf = TEMP_AMB - l.s * PR;
    l.T = t_inf + (l.T - t_inf) * k.t_decay;
    digitalWrite(LED_PIN[i], l.s ? HIGH : LOW);
  }
}

static void send(Writer &w) { Serial.write(wire, w.finish(wire)); }

static void send_hello() {
  Writer w;
  w.begin(T_HELLO);
  w.u8(PROTO_VERSION);
  w.u8(FW_MAJOR);
  w.u8(FW_MINOR);
  w.u8(N_LED);
  w.u16(REPORT_MS);
  w.u16(STEP_US / 1000);
  for (uint8_t i = 0; i < N_LED; i++) w.u8(LED_PIN[i]);
  for (uint8_t i = 0; i < N_LED; i++) w.f32(led[i].f0);
  send(w);
}

static void send_report() {
  Writer w;
  w.begin(T_REPORT);
  w.u16(report_seq++);
  w.u32(millis());
  w.f32(board_s());
  w.u8(cfg.mode);
  w.u8(step_mode);
  w.u8(cfg.reading);
  uint8_t bits = 0;
  for (uint8_t i = 0; i < N_LED; i++) bits |= led[i].s << i;
  w.u8(bits);
  w.f32(step_alpha);
  w.f32(cfg.w);
  w.f32(cfg.scale);
  w.f32(cfg.f_ref);
  w.f32(cfg.duty);
  w.u16(rx_ok);
  w.u16(rx_bad);
  for (uint8_t i = 0; i < N_LED; i++) {
    w.f32(led[i].f);
    w.f32(led[i].theta);
    w.f32(led[i].T);
  }
  send(w);
}

// Applies one parameter; returns an ACK status. Ranges reject nonsense before it reaches the model.
static uint8_t apply(uint8_t param, float v) {
  if (isnan(v) || isinf(v)) return A_RANGE;
  switch (param) {
    case P_ALPHA: if (fabsf(v) > 2 * M_PI) return A_RANGE; cfg.alpha = v; break;
    case P_W: if (v < 0 || v > 100) return A_RANGE; cfg.w = v; break;
    case P_MODE: if (v < 0 || v > 3 || v != floorf(v)) return A_RANGE; cfg.mode = (uint8_t)v; break;
    case P_SCALE: if (v < 0.01f || v > 1000) return A_RANGE; cfg.scale = v; break;
    case P_FREF: if (v < 0 || v > 20) return A_RANGE; cfg.f_ref = v; break;
    case P_READING: if (v != 0 && v != 1) return A_RANGE; cfg.reading = (uint8_t)v; break;
    case P_DUTY: if (v <= 0 || v >= 1) return A_RANGE; cfg.duty = v; break;
    case P_TIME: if (v < 0 || v > 1e6f) return A_RANGE; t_us = (uint64_t)(v * 1e6f); break;
    default: return A_UNKNOWN;
  }
  recompute();
  return A_OK;
}

static float read_f32(const uint8_t *p) {
  float v;
  memcpy(&v, p, 4);
  return v;
}

// One received frame (COBS already removed): check, dispatch, answer.
static void on_frame(uint8_t *b, int16_t n) {
  if (n < 4 || b[0] != PROTO_VERSION || proto_crc(b, n - 2) != (uint16_t)(b[n - 2] | (b[n - 1] << 8))) {
    rx_bad++;
    return;
  }
  uint8_t type = b[1], len = n - 4;
  if (type == T_SET && len == 6) {
    rx_ok++;
    uint8_t status = apply(b[3], read_f32(b + 4));
    Writer w;
    w.begin(T_ACK);
    w.u8(b[2]);
    w.u8(b[3]);
    w.u8(status);
    w.f32(read_f32(b + 4));
    send(w);
  } else if (type == T_QUERY && len == 0) {
    rx_ok++;
    send_hello();
  } else {
    rx_bad++;
  }
}

static void poll_serial() {
  while (Serial.available()) {
    uint8_t c = Serial.read();
    if (c != 0) {
      if (rx_n < sizeof(rx_buf)) rx_buf[rx_n++] = c;
      else rx_n = 0xFF;  // overlong: drop until the next delimiter
      continue;
    }
    if (rx_n > 0 && rx_n != 0xFF) {
      int16_t n = cobs_decode(rx_buf, rx_n);
      if (n < 0) rx_bad++;
      else on_frame(rx_buf, n);
    } else if (rx_n == 0xFF) {
      rx_bad++;
    }
    rx_n = 0;
  }
}

static uint32_t last_step_us, last_report_ms;

void setup() {
  for (uint8_t i = 0; i < N_LED; i++) pinMode(LED_PIN[i], OUTPUT);
  init_leds();
  recompute();
  Serial.begin(115200);
  send_hello();
  last_step_us = micros();
  last_report_ms = millis();
  set_sleep_mode(SLEEP_MODE_IDLE);  // timers and the UART keep running; the next interrupt wakes us
}

void loop() {
  poll_serial();
  // Fixed steps of STEP_US wall time, however late: the dynamics do not depend on loop jitter.
  while ((uint32_t)(micros() - last_step_us) >= STEP_US) {
    last_step_us += STEP_US;
    step();
  }
  if ((uint32_t)(millis() - last_report_ms) >= REPORT_MS) {
    last_report_ms += REPORT_MS;
    send_report();
  }
  sleep_mode();
}
