// The sensing board's I2C bus for the simavr harness: a TCA9548A multiplexer (0x70) with one
// module of five MLX90393 on each of its channels 0 (rearfoot) and 1 (forefoot), all on the
// ATmega328P's one TWI. The chips answer the datasheet's commands (SM, RM, RR, WR, EX, RT,
// NOP) with its status byte and conversion time, and report the field a callback gives for
// the instant their conversion ends, in raw LSB at the gain and resolution the firmware wrote.
// Faults on command: a chip that NACKs, one whose ADC is stuck (it answers, with frozen
// data), one whose every status has the ERROR bit, and a hung bus (SDA held low: no START).
#pragma once
#include <stdint.h>

#include "sim_avr.h"

#define MUX_ADDRESS 0x70
#define BUS_MODULES 2
#define CHIPS_PER_MODULE 5
#define BUS_CHIPS (BUS_MODULES * CHIPS_PER_MODULE)

enum chip_fault { CHIP_OK = 0, CHIP_NACK, CHIP_STUCK, CHIP_ERROR };

// t degC, x, y, z uT that chip `chip` (0..9: rear m1..m5, fore m1..m5) sees at time t_s
typedef void (*field_fn)(void* ctx, int chip, double t_s, double out[4]);

typedef struct {
  uint8_t address;        // 7-bit
  uint16_t reg[32];       // the volatile register file (0..2 used)
  int fault;
  int converting;         // an SM is running
  uint8_t axes;           // its zyxt selection
  avr_cycle_count_t done_cycle;
  int fresh;              // a finished conversion not yet read by RM
  uint16_t data[4];       // t, x, y, z result registers
  int reset_flag;         // RS: set at power-on and by RT, reported once
  uint8_t rx[8];          // the command being written
  int rx_len;
  uint8_t tx[9];          // the response to the last command
  int tx_len, tx_pos;
} mlx_chip_t;

typedef struct {
  avr_t* avr;
  avr_irq_t* twi_in;
  uint8_t mux_control;    // TCA9548A control register: bit c enables channel c
  mlx_chip_t chips[BUS_CHIPS];
  int hang;               // SDA held low: the master cannot make a START
  field_fn field;
  void* ctx;
  // the transaction in progress
  int mux_selected, reading, writing;
  int selected[BUS_CHIPS];
  // the TWI's own TWCR writer, wrapped to model the hang
  void (*twcr_write)(avr_t*, avr_io_addr_t, uint8_t, void*);
  void* twcr_param;
  uint64_t conversions, refused_starts;
} sensor_bus_t;

void sensor_bus_attach(sensor_bus_t* bus, avr_t* avr, field_fn field, void* ctx);
// Finish the conversions due by now (sampling the field at the instant each ends).
void sensor_bus_update(sensor_bus_t* bus);
