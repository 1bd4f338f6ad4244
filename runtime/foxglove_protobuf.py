"""Foxglove's well-known messages in protobuf, encoded by foxglove-sdk's own message types.

The recorder writes its Foxglove geometry channels (foxglove.FrameTransform, LaserScan, PosesInFrame,
SceneUpdate) in protobuf by default: viewers that read MCAP visuals only from protobuf or ROS 2 channels (Rerun:
transforms and poses) then show them too, and the files are smaller (see the README's measurements). The
payloads are made once, as the JSON form of runtime/foxglove.py; `encode` turns that form into the SDK's message
objects and their protobuf bytes, `schema` gives the FileDescriptorSet an MCAP channel is registered with.
No protobuf package is needed: the SDK carries both.
"""

from __future__ import annotations

import base64
import functools

PROTOBUF_SCHEMAS = ("foxglove.FrameTransform", "foxglove.LaserScan", "foxglove.PosesInFrame", "foxglove.SceneUpdate",
                    "foxglove.PointCloud")
_UNUSED = ("metadata", "triangles", "models")  # SceneEntity fields the deriver leaves empty


@functools.cache
def _types() -> dict:
    import foxglove.messages as fm

    return {"nested": {"pose": fm.Pose, "position": fm.Vector3, "orientation": fm.Quaternion, "size": fm.Vector3,
                       "color": fm.Color, "entities": fm.SceneEntity, "cubes": fm.CubePrimitive,
                       "spheres": fm.SpherePrimitive, "cylinders": fm.CylinderPrimitive, "arrows": fm.ArrowPrimitive,
                       "texts": fm.TextPrimitive, "deletions": fm.SceneEntityDeletion, "translation": fm.Vector3,
                       "rotation": fm.Quaternion, "poses": fm.Pose, "fields": fm.PackedElementField,
                       "lines": fm.LinePrimitive, "points": fm.Point3, "colors": fm.Color},
            "top": {name: getattr(fm, name.split(".", 1)[1]) for name in PROTOBUF_SCHEMAS},
            "fm": fm}


def _build(cls, d: dict):
    t = _types()
    fm = t["fm"]
    kw = {}
    for key, value in d.items():
        if key in _UNUSED:
            if value:
                raise ValueError(f"{key} is not converted to protobuf")
            continue
        if key in ("timestamp", "lifetime"):
            kw[key] = (fm.Timestamp if key == "timestamp" else fm.Duration)(value["sec"], value["nsec"])
        elif key == "type" and cls is fm.SceneEntityDeletion:
            kw[key] = fm.SceneEntityDeletionType.All if value == 1 else fm.SceneEntityDeletionType.MatchingId
        elif key == "type" and cls is fm.LinePrimitive:
            kw[key] = (fm.LinePrimitiveLineType.LineStrip, fm.LinePrimitiveLineType.LineLoop,
                       fm.LinePrimitiveLineType.LineList)[value]
        elif key == "type" and cls is fm.PackedElementField:
            kw[key] = {7: fm.PackedElementFieldNumericType.Float32}[value]
        elif key == "data" and cls is fm.PointCloud:
            kw[key] = base64.b64decode(value)  # base64 is the JSON form of bytes
        elif key in t["nested"]:
            nested = t["nested"][key]
            kw[key] = [_build(nested, v) for v in value] if isinstance(value, list) else _build(nested, value)
        else:
            kw[key] = value
    return cls(**kw)


def encode(name: str, payload: dict) -> bytes:
    """The protobuf bytes of a Foxglove message given in its JSON form."""
    return _build(_types()["top"][name], payload).encode()


@functools.cache
def schema(name: str) -> bytes:
    """The FileDescriptorSet of a Foxglove message type (an MCAP schema with encoding "protobuf")."""
    return bytes(_types()["top"][name].get_schema().data)
