// The sensing board's I2C bus (sensor_bus.h): what each MLX90393 and the TCA9548A do with the
// messages simavr's TWI master sends (START+address, a written byte, a byte to read, STOP).
// simavr expects a slave to answer each message at once with an IRQ back into the TWI (an ACK,
// or the byte read); when several devices answer a read, the bus is open-drain: their bytes AND.
#include "sensor_bus.h"

#include <math.h>
#include <string.h>

#include "avr_twi.h"

// MLX90393 status byte (datasheet): mode bits, ERROR, SED, RS, and D1:D0, the number of data
// bytes after the status (2 + 2 * D) of an RM answer
#define ST_BURST 0x80
#define ST_WOC 0x40
#define ST_SM 0x20
#define ST_ERROR 0x10
#define ST_RS 0x04

// uT per LSB, [GAIN_SEL][RES][xy, z], HALLCONF 0xC (datasheet sensitivity table)
static const double SENSITIVITY[8][4][2] = {
    {{0.751, 1.210}, {1.502, 2.420}, {3.004, 4.840}, {6.009, 9.680}},
    {{0.601, 0.968}, {1.202, 1.936}, {2.403, 3.872}, {4.840, 7.744}},
    {{0.451, 0.726}, {0.901, 1.452}, {1.803, 2.904}, {3.605, 5.808}},
    {{0.376, 0.605}, {0.751, 1.210}, {1.502, 2.420}, {3.004, 4.840}},
    {{0.300, 0.484}, {0.601, 0.968}, {1.202, 1.936}, {2.403, 3.872}},
    {{0.250, 0.403}, {0.501, 0.807}, {1.001, 1.613}, {2.003, 3.227}},
    {{0.200, 0.323}, {0.401, 0.645}, {0.801, 1.291}, {1.602, 2.581}},
    {{0.150, 0.242}, {0.300, 0.484}, {0.601, 0.968}, {1.202, 1.936}},
};
// temperature: 46244 LSB at 25 degC, 45.2 LSB per degC (datasheet)
#define T_LSB_AT_25 46244.0
#define T_LSB_PER_DEGC 45.2
static const uint8_t MODULE_ADDRESSES[CHIPS_PER_MODULE] = {0x0C, 0x0D, 0x0E, 0x0F, 0x10};

static int bit_count(uint8_t v) { int n = 0; for (; v; v >>= 1) n += v & 1; return n; }

// A single measurement's time (datasheet): standby 0.264 ms and active 0.432 ms, then per
// magnetic axis (2 + 2^DIG_FILT) 2^OSR 0.064 ms, and 0.192 2^OSR2 ms for the temperature.
// XYZ at DIG_FILT 2, OSR 1 gives the datasheet table's 3.00 ms.
static double conversion_s(const mlx_chip_t* c) {
  unsigned osr = c->reg[2] & 3, dig_filt = (c->reg[2] >> 2) & 7, osr2 = (c->reg[2] >> 11) & 3;
  double ms = 0.264 + 0.432 + bit_count(c->axes & 0x0E) * (2.0 + (1 << dig_filt)) * (1 << osr) * 0.064;
  if (c->axes & 1) ms += 0.192 * (1 << osr2);
  return ms * 1e-3;
}

static void power_on(mlx_chip_t* c) {
  uint8_t address = c->address;
  int fault = c->fault;
  memset(c, 0, sizeof *c);
  c->address = address;
  c->fault = fault;
  c->reg[0] = 0x007C;  // GAIN_SEL 7, HALLCONF 0xC
  c->reset_flag = 1;
}

// One magnetic value in the chip's output format: RES 0 and 1 signed 16 bit, RES 2 offset
// by 32768, RES 3 by 16384 (datasheet), clipped to what the register can hold.
static uint16_t magnetic_raw(double uT, double uT_per_lsb, unsigned res) {
  double lsb = round(uT / uT_per_lsb), low = -32768.0, high = 32767.0, offset = 0.0;
  if (res == 2) { low = 0.0; high = 65535.0; offset = 32768.0; }
  if (res == 3) { low = 0.0; high = 32767.0; offset = 16384.0; }
  lsb = fmin(fmax(lsb + offset, low), high);
  return (uint16_t)(int32_t)lsb;
}

static void finish_conversion(sensor_bus_t* bus, int k) {
  mlx_chip_t* c = &bus->chips[k];
  c->converting = 0;
  c->fresh = 1;
  bus->conversions++;
  if (c->fault == CHIP_STUCK) return;  // the ADC froze: the registers keep their last values
  double v[4];
  bus->field(bus->ctx, k, (double)c->done_cycle / bus->avr->frequency, v);
  unsigned gain = (c->reg[0] >> 4) & 7, res[3] = {(c->reg[2] >> 5) & 3, (c->reg[2] >> 7) & 3, (c->reg[2] >> 9) & 3};
  if (c->axes & 1) c->data[0] = (uint16_t)fmin(fmax(round(T_LSB_AT_25 + (v[0] - 25.0) * T_LSB_PER_DEGC), 0.0), 65535.0);
  for (int a = 0; a < 3; ++a)
    if (c->axes & (2 << a)) c->data[1 + a] = magnetic_raw(v[1 + a], SENSITIVITY[gain][res[a]][a == 2], res[a]);
}

void sensor_bus_update(sensor_bus_t* bus) {
  for (int k = 0; k < BUS_CHIPS; ++k)
    if (bus->chips[k].converting && bus->avr->cycle >= bus->chips[k].done_cycle) finish_conversion(bus, k);
}

static uint8_t status(mlx_chip_t* c, uint8_t bits) {
  uint8_t s = bits | (c->converting ? ST_SM : 0);
  if (c->reset_flag) { s |= ST_RS; c->reset_flag = 0; }
  if (c->fault == CHIP_ERROR) s |= ST_ERROR;
  return s;
}

// The command just written (at its STOP): what the chip does and the response it prepares.
static void execute(sensor_bus_t* bus, int k) {
  mlx_chip_t* c = &bus->chips[k];
  if (c->rx_len == 0) return;  // an address probe
  sensor_bus_update(bus);
  uint8_t cmd = c->rx[0], zyxt = cmd & 0x0F;
  c->tx_len = 1;
  c->tx_pos = 0;
  switch (cmd & 0xF0) {
    case 0x30:  // SM: start a single measurement of the zyxt selection
      if (c->converting || zyxt == 0) { c->tx[0] = status(c, ST_ERROR); break; }
      c->axes = zyxt;
      c->converting = 1;
      c->fresh = 0;
      c->done_cycle = bus->avr->cycle + (avr_cycle_count_t)(conversion_s(c) * bus->avr->frequency + 0.5);
      c->tx[0] = status(c, 0);
      break;
    case 0x40: {  // RM: the values of the selection, in the order t, x, y, z
      int n = 0;
      for (int a = 0; a < 4; ++a)
        if (zyxt & (1 << a)) { c->tx[1 + 2 * n] = c->data[a] >> 8; c->tx[2 + 2 * n] = c->data[a] & 0xFF; ++n; }
      if (n == 0) { c->tx[0] = status(c, ST_ERROR); break; }
      // ERROR: no new data (still converting, or read already)
      c->tx[0] = status(c, (uint8_t)((c->fresh && !c->converting ? 0 : ST_ERROR) | (n - 1)));
      c->fresh = 0;
      c->tx_len = 1 + 2 * n;
      break;
    }
    case 0x50:  // RR: a register
      if (c->rx_len < 2) { c->tx[0] = status(c, ST_ERROR); break; }
      c->tx[0] = status(c, 0);
      c->tx[1] = c->reg[(c->rx[1] >> 2) & 31] >> 8;
      c->tx[2] = c->reg[(c->rx[1] >> 2) & 31] & 0xFF;
      c->tx_len = 3;
      break;
    case 0x60:  // WR: data high, data low, register << 2
      if (c->rx_len < 4) { c->tx[0] = status(c, ST_ERROR); break; }
      c->reg[(c->rx[3] >> 2) & 31] = (uint16_t)(c->rx[1] << 8 | c->rx[2]);
      c->tx[0] = status(c, 0);
      break;
    case 0x80:  // EX: leave any mode
      c->converting = 0;
      c->tx[0] = status(c, 0);
      break;
    case 0xF0:  // RT: reset
      power_on(c);
      c->tx_len = 0;
      break;
    case 0x00:  // NOP
      c->tx[0] = status(c, 0);
      break;
    default:
      c->tx[0] = status(c, ST_ERROR);
  }
}

static void reply(sensor_bus_t* bus, uint8_t msg, uint8_t addr, uint8_t data) {
  avr_raise_irq(bus->twi_in, avr_twi_irq_msg(msg, addr, data));
}

static void end_transaction(sensor_bus_t* bus) {
  if (bus->writing)
    for (int k = 0; k < BUS_CHIPS; ++k)
      if (bus->selected[k]) execute(bus, k);
  memset(bus->selected, 0, sizeof bus->selected);
  bus->mux_selected = bus->reading = bus->writing = 0;
}

static void on_twi(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  sensor_bus_t* bus = param;
  avr_twi_msg_irq_t m;
  m.u.v = value;
  uint8_t msg = m.u.twi.msg, addr = m.u.twi.addr;
  if (msg & TWI_COND_STOP) end_transaction(bus);
  if (msg & TWI_COND_START) {
    end_transaction(bus);  // a repeated START ends the write before it
    uint8_t a7 = addr >> 1;
    int any = 0;
    if (a7 == MUX_ADDRESS) any = bus->mux_selected = 1;
    for (int k = 0; k < BUS_CHIPS; ++k) {
      mlx_chip_t* c = &bus->chips[k];
      int on_channel = (bus->mux_control >> (k / CHIPS_PER_MODULE)) & 1;
      if (on_channel && c->address == a7 && c->fault != CHIP_NACK) {
        bus->selected[k] = any = 1;
        c->rx_len = 0;
        c->tx_pos = 0;
      }
    }
    bus->reading = any && (addr & 1);
    bus->writing = any && !(addr & 1);
    if (any) reply(bus, TWI_COND_ACK, addr, 1);
    return;
  }
  if ((msg & TWI_COND_WRITE) && bus->writing) {
    uint8_t byte = m.u.twi.data;
    if (bus->mux_selected) bus->mux_control = byte;
    for (int k = 0; k < BUS_CHIPS; ++k) {
      mlx_chip_t* c = &bus->chips[k];
      if (bus->selected[k] && c->rx_len < (int)sizeof c->rx) c->rx[c->rx_len++] = byte;
    }
    reply(bus, TWI_COND_ACK, addr, 1);
  }
  if ((msg & TWI_COND_READ) && bus->reading) {
    uint8_t byte = 0xFF;  // open drain: nobody driving reads high
    if (bus->mux_selected) byte &= bus->mux_control;
    for (int k = 0; k < BUS_CHIPS; ++k) {
      mlx_chip_t* c = &bus->chips[k];
      if (!bus->selected[k]) continue;
      byte &= c->tx_pos < c->tx_len ? c->tx[c->tx_pos] : 0xFF;
      c->tx_pos++;
    }
    reply(bus, TWI_COND_READ, addr, byte);
  }
}

// TWCR writes pass to the TWI, except, while the bus hangs, those that ask for a START: the
// master waits for a free bus, so its TWINT never comes (the firmware's I2C timeout must act).
static void on_twcr(avr_t* avr, avr_io_addr_t addr, uint8_t v, void* param) {
  sensor_bus_t* bus = param;
  if (bus->hang && (v & (1 << 2)) && (v & (1 << 5))) {  // TWEN and TWSTA
    bus->refused_starts++;
    return;
  }
  bus->twcr_write(avr, addr, v, bus->twcr_param);
}

void sensor_bus_attach(sensor_bus_t* bus, avr_t* avr, field_fn field, void* ctx) {
  memset(bus, 0, sizeof *bus);
  bus->avr = avr;
  bus->field = field;
  bus->ctx = ctx;
  for (int k = 0; k < BUS_CHIPS; ++k) {
    bus->chips[k].address = MODULE_ADDRESSES[k % CHIPS_PER_MODULE];
    power_on(&bus->chips[k]);
  }
  bus->twi_in = avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), on_twi, bus);
  const avr_io_addr_t twcr = 0xBC;  // ATmega328P
  bus->twcr_write = avr->io[AVR_DATA_TO_IO(twcr)].w.c;
  bus->twcr_param = avr->io[AVR_DATA_TO_IO(twcr)].w.param;
  avr->io[AVR_DATA_TO_IO(twcr)].w.c = on_twcr;
  avr->io[AVR_DATA_TO_IO(twcr)].w.param = bus;
}
