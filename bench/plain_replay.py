"""What a user would run instead of `silog replay --rate max`: the mcap library's reader and a
reliable, BLOCK Zenoh publisher per topic, nothing else (bench/replay.py times it as a whole
process).

    python bench/plain_replay.py LOG CONNECT LISTEN PREFIX
"""

import sys
import time

import zenoh
from mcap.reader import make_reader

log, connect, listen, prefix = sys.argv[1:5]
config = zenoh.Config()
config.insert_json5("mode", '"peer"')
config.insert_json5("scouting/multicast/enabled", "false")
config.insert_json5("listen/endpoints", f'["{listen}"]')
config.insert_json5("connect/endpoints", f'["{connect}"]')
with zenoh.open(config) as session, open(log, "rb") as stream:
    reader = make_reader(stream)
    publishers = {
        channel.id: session.declare_publisher(
            f"{prefix}/{channel.topic.strip('/')}",
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        for channel in reader.get_summary().channels.values()
    }
    # As `silog replay --wait-subscribers`: a put before the subscriber matches goes nowhere.
    while not all(p.matching_status.matching for p in publishers.values()):
        time.sleep(0.02)
    for _, channel, message in reader.iter_messages():
        publishers[channel.id].put(message.data)
