"""Size limits of the wire protocol. See docs/protocol.md §Limits."""

from __future__ import annotations

#: Largest message the application accepts; a bigger one (under MAX_SOCKET_BYTES) gets
#: a `too_large` error reply.
MAX_MESSAGE_BYTES = 16 * 1024 * 1024
#: Largest message that is always answered (with `too_large` when over MAX_MESSAGE_BYTES);
#: libzmq drops the connection on a message bigger than the socket limit below.
MAX_SOCKET_BYTES = 32 * 1024 * 1024
#: Room for CURVE's framing of one message (the MESSAGE command name, a nonce, the MAC
#: and a flags byte: 33 bytes), which libzmq counts against ZMQ_MAXMSGSIZE.
CURVE_FRAME_SLACK_BYTES = 256
#: ZMQ_MAXMSGSIZE on every socket: a MAX_SOCKET_BYTES message fits with or without CURVE.
ZMQ_MAXMSGSIZE_BYTES = MAX_SOCKET_BYTES + CURVE_FRAME_SLACK_BYTES
#: Longest run_id.
MAX_RUN_ID_LEN = 96
#: Rows per fetch chunk (a 23,400-row babble arrives in 3 chunks).
DEFAULT_FETCH_ROWS = 10_000
#: Most rows one fetch may ask for.
MAX_FETCH_ROWS = 50_000
#: Most runs one list_runs reply holds (about 1.5 MB at the longest run_ids).
MAX_LIST_RUNS = 10_000
#: Bytes of envelope and field overhead allowed for on top of a run's activation array.
ENVELOPE_OVERHEAD_BYTES = 64 * 1024


def start_run_bytes(max_ticks: int) -> int:
    """Upper bound of an encoded start_run carrying `max_ticks` × 3 float64 activations."""
    return max_ticks * 3 * 8 + ENVELOPE_OVERHEAD_BYTES


def check_run_fits(max_ticks: int) -> None:
    """Raise ValueError if the longest allowed run cannot travel in one message."""
    if start_run_bytes(max_ticks) > MAX_MESSAGE_BYTES:
        raise ValueError(
            f"max run length of {max_ticks} ticks needs {start_run_bytes(max_ticks)} bytes, over "
            f"the {MAX_MESSAGE_BYTES}-byte message limit"
        )

# A feedback run (docs/protocol.md §8.1). Gains are refused outside [0, max].
#: Largest proportional gain P, dimensionless (the authors used 4).
FEEDBACK_P_MAX = 50.0
#: Largest integral gain I, 1/s (the authors used 5).
FEEDBACK_I_MAX_PER_S = 100.0
#: Largest derivative gain D, s (the authors used 0.05).
FEEDBACK_D_MAX_S = 5.0
#: Longest injected sensor delay, ticks (12.8 s at 78 Hz).
FEEDBACK_MAX_DELAY_TICKS = 1000
#: Wind-up clamp: the integral term's correction of each angle input, |I·∫e|, stays within
#: this many degrees (∫e is clamped to ±this / I, deg·s).
FEEDBACK_INTEGRAL_LIMIT_DEG = 30.0
#: Most hidden units of a feedback run's map (the loop evaluates it every tick).
FEEDBACK_MAX_HIDDEN = 256
