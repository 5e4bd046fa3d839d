#!/usr/bin/env python3
"""Reads a `vinept map` output folder's map.mcap with other tools than vinept's: the `mcap`
reader and Foxglove's published protobuf schemas (`foxglove-schemas-protobuf`), pinned in
scripts/eval-requirements.txt. Checks that

* every channel's schema is a Foxglove schema by name, protobuf-encoded, and its descriptor is
  the published one;
* every message decodes with the published class;
* what it holds is the folder's other files: the landmarks of map.csv (ENU positions, classes,
  σ ellipsoids), map.geojson's features, rows.geojson's rows, and trajectory.csv's keyframes as
  LocationFix and FrameTransform.

    scripts/check_foxglove_mcap.py out/february_short

Prints a summary and exits 1 on the first disagreement.
"""

import csv
import importlib
import json
import math
import sys
from pathlib import Path

import numpy as np
from google.protobuf import descriptor_pb2
from mcap.reader import make_reader

from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.GeoJSON_pb2 import GeoJSON
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

CLASSES = {
    "foxglove.GeoJSON": GeoJSON,
    "foxglove.LocationFix": LocationFix,
    "foxglove.SceneUpdate": SceneUpdate,
    "foxglove.FrameTransform": FrameTransform,
}
ELLIPSOID_SIGMA = 3.0


def fail(message):
    print(f"check_foxglove_mcap: FAILED: {message}")
    sys.exit(1)


def without_json_names(message):
    """protoc fills in json_name, CopyToProto leaves it out; neither changes the wire format."""
    for field in message.field:
        field.ClearField("json_name")
    for nested in message.nested_type:
        without_json_names(nested)
    return message


def same_descriptors(schema_data):
    """Every foxglove message type the schema's FileDescriptorSet holds (the type and all it
    depends on) equals the published package's; returns how many were compared."""
    files = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    compared = 0
    for f in files.file:
        if f.package != "foxglove":
            continue
        for m in f.message_type:
            published = descriptor_pb2.DescriptorProto()
            getattr(importlib.import_module(f"foxglove_schemas_protobuf.{m.name}_pb2"), m.name).DESCRIPTOR.CopyToProto(published)
            if without_json_names(m) != without_json_names(published):
                return None
            compared += 1
    return compared


def main(folder):
    folder = Path(folder)
    messages = {}
    with open(folder / "map.mcap", "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            cls = CLASSES.get(schema.name)
            if cls is None or schema.encoding != "protobuf" or channel.message_encoding != "protobuf":
                fail(f"{channel.topic}: schema {schema.name} ({schema.encoding}/{channel.message_encoding}) is not a Foxglove protobuf schema")
            if not same_descriptors(schema.data):
                fail(f"{channel.topic}: a descriptor of {schema.name} differs from foxglove-schemas-protobuf's")
            messages.setdefault(channel.topic, []).append((message.log_time, cls.FromString(message.data)))
    print("topics: " + ", ".join(f"{t} ({len(m)} × {type(m[0][1]).DESCRIPTOR.full_name})" for t, m in sorted(messages.items())))

    # The map: GeoJSON features equal map.geojson's, each with a name and a style.
    (_, geo), = messages["/vinept/map"]
    features = json.loads(geo.geojson)["features"]
    reference = json.loads((folder / "map.geojson").read_text())["features"]
    if [f["geometry"] for f in features] != [f["geometry"] for f in reference]:
        fail("/vinept/map: geometries differ from map.geojson")
    if any("name" not in f["properties"] or "color" not in f["properties"]["style"] for f in features):
        fail("/vinept/map: a feature without a name or a style colour")
    (_, rows), = messages["/vinept/rows"]
    if [f["geometry"] for f in json.loads(rows.geojson)["features"]] != [f["geometry"] for f in json.loads((folder / "rows.geojson").read_text())["features"]]:
        fail("/vinept/rows: geometries differ from rows.geojson")

    # The scene: one entity per landmark of map.csv, at its ENU position, plus the trajectory.
    with open(folder / "map.csv") as f:
        landmarks = list(csv.DictReader(f))
    (_, scene), = messages["/vinept/scene"]
    entities = {e.id: e for e in scene.entities}
    worst_position = worst_sigma = 0.0
    for row in landmarks:
        e = entities.get(f"{row['class']} {row['id']}")
        if e is None or e.frame_id != "enu":
            fail(f"/vinept/scene: no entity for {row['class']} {row['id']} in frame enu")
        ellipsoid = e.spheres[0]
        p = ellipsoid.pose.position
        enu = np.array([float(row["east"]), float(row["north"]), float(row["up"])])
        worst_position = max(worst_position, float(np.abs(np.array([p.x, p.y, p.z]) - enu).max()))
        # The ellipsoid's east and north extent: the covariance's diagonal, through its axes.
        q = ellipsoid.pose.orientation
        rotation = quaternion_matrix(q.w, q.x, q.y, q.z)
        radii = np.array([ellipsoid.size.x, ellipsoid.size.y, ellipsoid.size.z]) / (2 * ELLIPSOID_SIGMA)
        covariance = rotation @ np.diag(radii**2) @ rotation.T
        for axis, key in ((0, "sigma_e"), (1, "sigma_n")):
            worst_sigma = max(worst_sigma, abs(math.sqrt(covariance[axis, axis]) - float(row[key])))
    if worst_position > 0.5e-4 + 1e-9 or worst_sigma > 0.5e-4 + 1e-9:
        fail(f"/vinept/scene: positions {worst_position:.2e} m, σ {worst_sigma:.2e} m from map.csv")
    if len(entities) != len(landmarks) + 1 or "trajectory" not in entities:
        fail(f"/vinept/scene: {len(entities)} entities for {len(landmarks)} landmarks and the trajectory")

    # The trajectory: a LocationFix and a FrameTransform per keyframe, at its stamp.
    with open(folder / "trajectory.csv") as f:
        keyframes = list(csv.DictReader(f))
    fixes, transforms = messages["/vinept/trajectory"], messages["/tf"]
    if len(fixes) != len(keyframes) or len(transforms) != len(keyframes):
        fail(f"{len(fixes)} fixes and {len(transforms)} transforms for {len(keyframes)} keyframes")
    worst_degrees = worst_metres = 0.0
    for k, (t_fix, fix), (t_tf, tf) in zip(keyframes, fixes, transforms):
        stamp = int(k["stamp_ns"])
        if t_fix != stamp or t_tf != stamp or fix.timestamp.seconds * 10**9 + fix.timestamp.nanos != stamp:
            fail(f"keyframe {stamp}: stamped {t_fix} / {t_tf}")
        worst_degrees = max(worst_degrees, abs(fix.latitude - float(k["lat"])), abs(fix.longitude - float(k["lon"])))
        t = tf.translation
        worst_metres = max(worst_metres, abs(t.x - float(k["east"])), abs(t.y - float(k["north"])), abs(t.z - float(k["up"])))
        if tf.parent_frame_id != "enu" or tf.child_frame_id != "base_link":
            fail(f"/tf: {tf.parent_frame_id} → {tf.child_frame_id}")
    if worst_degrees > 0.5e-9 + 1e-13 or worst_metres > 0.5e-4 + 1e-9:
        fail(f"trajectory: {worst_degrees:.2e}° / {worst_metres:.2e} m from trajectory.csv")
    print(f"map: {len(features)} features, {len(json.loads(rows.geojson)['features'])} rows; scene: {len(landmarks)} landmarks within {worst_position:.1e} m "
          f"and σ within {worst_sigma:.1e} m of map.csv; trajectory: {len(keyframes)} fixes within {worst_degrees:.1e}° and transforms within {worst_metres:.1e} m of trajectory.csv")
    print("check_foxglove_mcap: OK")


def quaternion_matrix(w, x, y, z):
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
