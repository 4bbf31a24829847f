/**
 * @file bench_e2e.h
 * @brief Rolling counter and checksum of the RUVIFIST bench data frames (hand-written).
 *
 * The DBC (bench.dbc) and the generated bench.{c,h} define the bit layout; cantools does not
 * generate E2E logic, so this header is the firmware half of firmware_protocol/e2e.py:
 * CRC-8/AUTOSAR (poly 0x2F, init 0xFF, xor-out 0xFF, not reflected) over bytes 1..n-1 of the
 * packed frame followed by one data-id byte (the low byte of the frame id), stored in byte 0
 * (AUTOSAR E2E profile 2 with a single data id). The counter is the low nibble of byte 1.
 *
 * Usage after bench_xxx_pack(buf, &msg, 8):  bench_e2e_protect(buf, 8, FRAME_ID);
 */
#ifndef BENCH_E2E_H
#define BENCH_E2E_H

#include <stddef.h>
#include <stdint.h>
#include <stdbool.h>

static inline uint8_t bench_e2e_crc8_update(uint8_t crc, uint8_t byte)
{
    int bit;

    crc ^= byte;
    for (bit = 0; bit < 8; bit++) {
        crc = (uint8_t)(((crc & 0x80u) != 0u) ? (((unsigned)crc << 1) ^ 0x2Fu) : ((unsigned)crc << 1));
    }
    return crc;
}

/** CRC over data[1..len-1] plus the data id (low byte of frame_id). */
static inline uint8_t bench_e2e_checksum(const uint8_t *data, size_t len, uint32_t frame_id)
{
    uint8_t crc = 0xFFu;
    size_t i;

    for (i = 1u; i < len; i++) {
        crc = bench_e2e_crc8_update(crc, data[i]);
    }
    crc = bench_e2e_crc8_update(crc, (uint8_t)(frame_id & 0xFFu));
    return (uint8_t)(crc ^ 0xFFu);
}

/** Write the checksum into byte 0 of a packed data frame. */
static inline void bench_e2e_protect(uint8_t *data, size_t len, uint32_t frame_id)
{
    data[0] = bench_e2e_checksum(data, len, frame_id);
}

/** True if byte 0 matches the checksum of the rest of the frame. */
static inline bool bench_e2e_check(const uint8_t *data, size_t len, uint32_t frame_id)
{
    return data[0] == bench_e2e_checksum(data, len, frame_id);
}

#endif /* BENCH_E2E_H */
