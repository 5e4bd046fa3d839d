#!/usr/bin/env python3
"""One campaign in the three storages vinept reads, written by other tools, for comparing them
(issue 22's peak-RSS table): a standalone ROS 2 MCAP (as `vinept simulate` writes it) rewritten
as a ROS1 `.bag` (each CDR payload converted to ROS1 serialisation by `rosbags`, chunks
compressed with --ros1-compression, as `rosbag record --lz4` does) and as a rosbag2 sqlite3
directory (CDR payloads as they are), with the Python `mcap` and `rosbags` packages
(scripts/fixtures-requirements.txt), not with vinept. Messages keep their log times and order.

    python3 -m venv /tmp/fx && /tmp/fx/bin/pip install -r scripts/fixtures-requirements.txt
    /tmp/fx/bin/python scripts/convert_campaign.py campaign.mcap --ros1 campaign.bag --rosbag2 campaign_rosbag2
"""

import argparse
import shutil
from pathlib import Path

from mcap.reader import make_reader
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin, Writer as Bag2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

COMPRESSION = {"none": None, "bz2": Bag1Writer.CompressionFormat.BZ2, "lz4": Bag1Writer.CompressionFormat.LZ4}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mcap", type=Path)
    parser.add_argument("--ros1", type=Path, help="ROS1 bag to write")
    parser.add_argument("--ros1-compression", choices=sorted(COMPRESSION), default="lz4")
    parser.add_argument("--rosbag2", type=Path, help="rosbag2 sqlite3 directory to write")
    args = parser.parse_args()

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    ros1 = rosbag2 = None
    if args.ros1:
        args.ros1.unlink(missing_ok=True)
        ros1 = Bag1Writer(args.ros1)
        if COMPRESSION[args.ros1_compression] is not None:
            ros1.set_compression(COMPRESSION[args.ros1_compression])
        ros1.open()
    if args.rosbag2:
        shutil.rmtree(args.rosbag2, ignore_errors=True)
        rosbag2 = Bag2Writer(args.rosbag2, version=8, storage_plugin=StoragePlugin.SQLITE3)
        rosbag2.open()
    connections = {}
    count = 0
    with open(args.mcap, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if channel.topic not in connections:
                if schema.name not in typestore.fielddefs:
                    typestore.register(get_types_from_msg(schema.data.decode(), schema.name))
                connections[channel.topic] = (
                    ros1 and ros1.add_connection(channel.topic, schema.name, typestore=typestore),
                    rosbag2 and rosbag2.add_connection(channel.topic, schema.name, typestore=typestore),
                )
            to_ros1, to_rosbag2 = connections[channel.topic]
            if ros1:
                ros1.write(to_ros1, message.log_time, bytes(typestore.cdr_to_ros1(message.data, schema.name)))
            if rosbag2:
                rosbag2.write(to_rosbag2, message.log_time, message.data)
            count += 1
    for writer in (ros1, rosbag2):
        if writer:
            writer.close()
    print(f"converted {count} messages on {len(connections)} topics from {args.mcap}")


if __name__ == "__main__":
    main()
