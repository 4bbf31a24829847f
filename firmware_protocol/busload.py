"""Bus load of the bench protocol at its default rates (``GenMsgCycleTime`` in the DBC).

A classic CAN data frame with an 11-bit id and n data bytes is 47 + 8n bits including the
3-bit intermission, plus at most floor((34 + 8n - 1) / 4) stuff bits (the usual worst-case
bound over the 34 + 8n stuffable bits). Load = sum(frames/s x bits) / bitrate.

>>> round(bus_load(500_000).worst_case_fraction * 100, 1)
11.9
"""
from __future__ import annotations

from dataclasses import dataclass

from firmware_protocol.database import load_database

DEFAULT_BITRATE_BPS = 500_000


def frame_bits(data_length: int, *, worst_case_stuffing: bool = True, extended_id: bool = False) -> int:
    """Bits on the wire for one classic data frame, intermission included."""
    if not 0 <= data_length <= 8:
        raise ValueError(f"a classic CAN frame carries 0..8 data bytes, not {data_length}")
    fixed = 67 if extended_id else 47
    stuffable = (54 if extended_id else 34) + 8 * data_length
    return fixed + 8 * data_length + ((stuffable - 1) // 4 if worst_case_stuffing else 0)


@dataclass(frozen=True)
class BusLoad:
    """Periodic traffic of the protocol on one bus.

    Attributes
    ----------
    frames_per_s : float
        Periodic frames per second (commands and acks are on demand and excluded).
    bits_per_s_nominal, bits_per_s_worst_case : float
        Without stuff bits and with the worst-case number of stuff bits.
    bitrate_bps : int
    """

    frames_per_s: float
    bits_per_s_nominal: float
    bits_per_s_worst_case: float
    bitrate_bps: int

    @property
    def nominal_fraction(self) -> float:
        return self.bits_per_s_nominal / self.bitrate_bps

    @property
    def worst_case_fraction(self) -> float:
        return self.bits_per_s_worst_case / self.bitrate_bps


def bus_load(bitrate_bps: int = DEFAULT_BITRATE_BPS, rates_hz: dict[str, float] | None = None) -> BusLoad:
    """Bus load of the periodic frames.

    Parameters
    ----------
    bitrate_bps : int
        Bus bit rate.
    rates_hz : dict, optional
        Frame name to rate, overriding the DBC's cycle times (e.g. after SET_PUBLISH_RATE).
    """
    rates_hz = rates_hz or {}
    frames = nominal = worst = 0.0
    for message in load_database().messages:
        if message.name in rates_hz:
            rate = float(rates_hz[message.name])
        elif message.cycle_time:
            rate = 1000.0 / message.cycle_time
        else:
            continue
        frames += rate
        nominal += rate * frame_bits(message.length, worst_case_stuffing=False)
        worst += rate * frame_bits(message.length)
    return BusLoad(frames, nominal, worst, int(bitrate_bps))


if __name__ == "__main__":
    load = bus_load()
    print(f"{load.frames_per_s:.0f} frames/s, {load.nominal_fraction:.1%} without stuffing, "
          f"{load.worst_case_fraction:.1%} worst case of {load.bitrate_bps / 1000:.0f} kbit/s")
