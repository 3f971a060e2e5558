"""QoS profiles shared by the batwing nodes (keep publishers and subscribers compatible)."""

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

#: High-rate sample streams (currents, joint states): reliable, with 0.5 s of history at 2 kHz
#: (a subscriber stalled for 100 ms at 2 kHz overran a depth of 200: bench/driver_max_rate.py).
SAMPLES = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)

#: The latest sample only: best effort, depth 1, for a consumer that wants the current value now
#: and then, not the stream (the twin's rig-phase follower at 20 Hz of a 1 kHz topic): no
#: acknowledgements to the writer, no history to drain (compatible with a SAMPLES writer).
LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                    reliability=ReliabilityPolicy.BEST_EFFORT,
                    durability=DurabilityPolicy.VOLATILE)

#: Commands: reliable, a short history.
COMMANDS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)

#: Status and analysis results: reliable, transient local so late joiners get the last one.
STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)


def with_depth(profile: QoSProfile, depth: int) -> QoSProfile:
    """``profile`` with another history depth (local to the endpoint: it does not change QoS
    compatibility), its other policies the same."""
    return QoSProfile(history=profile.history, depth=depth, reliability=profile.reliability,
                      durability=profile.durability)
