#!/usr/bin/env python3
"""Decodes an armrt MCAP log with the official Python readers (mcap + mcap-ros2-support) and prints
one JSON line per topic: message count, first and last log time, and the first decoded message.

    scripts/mcap_check.py runs/<run>.mcap
"""
import json
import math
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main(path: str) -> int:
    topics: dict = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            print(json.dumps({"error": "no summary: the file was not finished"}))
            return 1
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            t = topics.setdefault(
                channel.topic,
                {"schema": schema.name, "encoding": channel.message_encoding, "count": 0},
            )
            if t["count"] == 0:
                t["first_log_time"] = message.log_time
                t["first"] = to_plain(decoded)
            t["count"] += 1
            t["last_log_time"] = message.log_time
    print(json.dumps({"topics": topics, "summary_message_count": summary.statistics.message_count}))
    return 0


def to_plain(msg):
    """ROS 2 message objects → JSON-able dicts."""
    if hasattr(msg, "__slots__"):
        return {k: to_plain(getattr(msg, k)) for k in msg.__slots__}
    if isinstance(msg, (list, tuple)):
        return [to_plain(x) for x in msg]
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    if isinstance(msg, float) and not math.isfinite(msg):
        # JSON has no NaN or infinity (the steering channel's unused fields are NaN): as strings.
        return str(msg)
    return msg


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
