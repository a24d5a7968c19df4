#!/usr/bin/env python3
"""Dev check, not run by CI: decode every message of a vgrasp recording with
the third-party Python readers (pip install mcap mcap-protobuf-support).

    vgrasp run scripts/pick_and_place.rhai --record pp.mcap
    python3 docs/tools/read_mcap.py pp.mcap

Protobuf channels are decoded from the schemas the file carries (nothing of
vgrasp's is used), JSON channels with json.loads. Prints one line per topic:
its schema, message count, time span and the start of one decoded message;
exits 1 if a message fails to decode or the log times go backwards.
"""
import json
import sys
from collections import OrderedDict

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def main(path):
    factory = DecoderFactory()
    decoders = {}
    topics = OrderedDict()
    last, decoded = -1, 0
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if message.log_time < last:
                print(f"log time goes back at {channel.topic}", file=sys.stderr)
                return 1
            last = message.log_time
            if channel.message_encoding == "json":
                value = json.loads(message.data)
            else:
                if schema.id not in decoders:
                    decoders[schema.id] = factory.decoder_for(channel.message_encoding, schema)
                value = decoders[schema.id](message.data)
            decoded += 1
            t = topics.setdefault(channel.topic, {"schema": schema.name, "n": 0, "first": message.log_time,
                                                  "sample": value})
            t["n"] += 1
            t["last"] = message.log_time
    for topic, t in topics.items():
        text = " ".join(str(t["sample"]).split())[:80]
        print(f"{topic:22} {t['schema']:28} {t['n']:5} msgs {t['first'] / 1e9:6.2f}-{t['last'] / 1e9:6.2f} s  {text}")
    print(f"{decoded} messages decoded")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
