"""The EGM protobuf messages, from a descriptor built in code (no protoc, no generated file).

Mirrors ``egm_subset.proto`` beside this file: ABB's names and field numbers, proto2,
package ``abb.egm``. The descriptor lives in a private pool so that another EGM
module loaded in the same process (with the full ``egm.proto``) cannot clash with it.
"""

from __future__ import annotations

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

_F = descriptor_pb2.FieldDescriptorProto
_OPTIONAL, _REQUIRED, _REPEATED = _F.LABEL_OPTIONAL, _F.LABEL_REQUIRED, _F.LABEL_REPEATED
_DOUBLE, _UINT32, _UINT64, _BOOL = _F.TYPE_DOUBLE, _F.TYPE_UINT32, _F.TYPE_UINT64, _F.TYPE_BOOL
_MESSAGE, _ENUM = _F.TYPE_MESSAGE, _F.TYPE_ENUM

PACKAGE = "abb.egm"

# message name -> [(field name, number, label, type, type name or None, default or None)]
_MESSAGES: dict[str, list[tuple[str, int, int, int, str | None, str | None]]] = {
    "EgmHeader": [
        ("seqno", 1, _OPTIONAL, _UINT32, None, None),
        ("tm", 2, _OPTIONAL, _UINT32, None, None),
        ("mtype", 3, _OPTIONAL, _ENUM, "EgmHeader.MessageType", "MSGTYPE_UNDEFINED"),
    ],
    "EgmCartesian": [(axis, i + 1, _REQUIRED, _DOUBLE, None, None) for i, axis in enumerate("xyz")],
    "EgmQuaternion": [(f"u{i}", i + 1, _REQUIRED, _DOUBLE, None, None) for i in range(4)],
    "EgmEuler": [(axis, i + 1, _REQUIRED, _DOUBLE, None, None) for i, axis in enumerate("xyz")],
    "EgmClock": [("sec", 1, _REQUIRED, _UINT64, None, None), ("usec", 2, _REQUIRED, _UINT64, None, None)],
    "EgmPose": [
        ("pos", 1, _OPTIONAL, _MESSAGE, "EgmCartesian", None),
        ("orient", 2, _OPTIONAL, _MESSAGE, "EgmQuaternion", None),
        ("euler", 3, _OPTIONAL, _MESSAGE, "EgmEuler", None),
    ],
    "EgmJoints": [("joints", 1, _REPEATED, _DOUBLE, None, None)],
    "EgmPlanned": [
        ("joints", 1, _OPTIONAL, _MESSAGE, "EgmJoints", None),
        ("cartesian", 2, _OPTIONAL, _MESSAGE, "EgmPose", None),
        ("externalJoints", 3, _OPTIONAL, _MESSAGE, "EgmJoints", None),
        ("time", 4, _OPTIONAL, _MESSAGE, "EgmClock", None),
    ],
    "EgmFeedBack": [
        ("joints", 1, _OPTIONAL, _MESSAGE, "EgmJoints", None),
        ("cartesian", 2, _OPTIONAL, _MESSAGE, "EgmPose", None),
        ("externalJoints", 3, _OPTIONAL, _MESSAGE, "EgmJoints", None),
        ("time", 4, _OPTIONAL, _MESSAGE, "EgmClock", None),
    ],
    "EgmMotorState": [("state", 1, _REQUIRED, _ENUM, "EgmMotorState.MotorStateType", None)],
    "EgmMCIState": [("state", 1, _REQUIRED, _ENUM, "EgmMCIState.MCIStateType", "MCI_UNDEFINED")],
    "EgmRapidCtrlExecState": [
        ("state", 1, _REQUIRED, _ENUM, "EgmRapidCtrlExecState.RapidCtrlExecStateType", "RAPID_UNDEFINED"),
    ],
    "EgmRobot": [
        ("header", 1, _OPTIONAL, _MESSAGE, "EgmHeader", None),
        ("feedBack", 2, _OPTIONAL, _MESSAGE, "EgmFeedBack", None),
        ("planned", 3, _OPTIONAL, _MESSAGE, "EgmPlanned", None),
        ("motorState", 4, _OPTIONAL, _MESSAGE, "EgmMotorState", None),
        ("mciState", 5, _OPTIONAL, _MESSAGE, "EgmMCIState", None),
        ("mciConvergenceMet", 6, _OPTIONAL, _BOOL, None, None),
        ("rapidExecState", 8, _OPTIONAL, _MESSAGE, "EgmRapidCtrlExecState", None),
        ("utilizationRate", 10, _OPTIONAL, _DOUBLE, None, None),
    ],
    "EgmSensor": [
        ("header", 1, _OPTIONAL, _MESSAGE, "EgmHeader", None),
        ("planned", 2, _OPTIONAL, _MESSAGE, "EgmPlanned", None),
    ],
}

# enclosing message -> {enum name: [(value name, number)]}
_ENUMS: dict[str, dict[str, list[tuple[str, int]]]] = {
    "EgmHeader": {"MessageType": [("MSGTYPE_UNDEFINED", 0), ("MSGTYPE_COMMAND", 1), ("MSGTYPE_DATA", 2),
                                  ("MSGTYPE_CORRECTION", 3), ("MSGTYPE_PATH_CORRECTION", 4)]},
    "EgmMotorState": {"MotorStateType": [("MOTORS_UNDEFINED", 0), ("MOTORS_ON", 1), ("MOTORS_OFF", 2)]},
    "EgmMCIState": {"MCIStateType": [("MCI_UNDEFINED", 0), ("MCI_ERROR", 1), ("MCI_STOPPED", 2),
                                     ("MCI_RUNNING", 3)]},
    "EgmRapidCtrlExecState": {"RapidCtrlExecStateType": [("RAPID_UNDEFINED", 0), ("RAPID_STOPPED", 1),
                                                         ("RAPID_RUNNING", 2)]},
}

# enum values used by the drivers
MSGTYPE_DATA = 2
MSGTYPE_CORRECTION = 3
MOTORS_UNDEFINED, MOTORS_ON, MOTORS_OFF = 0, 1, 2
MCI_UNDEFINED, MCI_ERROR, MCI_STOPPED, MCI_RUNNING = 0, 1, 2, 3
RAPID_UNDEFINED, RAPID_STOPPED, RAPID_RUNNING = 0, 1, 2


def file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """The ``FileDescriptorProto`` of the subset, as protoc would produce it from the .proto."""
    fd = descriptor_pb2.FileDescriptorProto(name="suction_gym/egm_subset.proto", package=PACKAGE, syntax="proto2")
    for name, fields in _MESSAGES.items():
        message = fd.message_type.add(name=name)
        for enum_name, values in _ENUMS.get(name, {}).items():
            enum = message.enum_type.add(name=enum_name)
            for value_name, number in values:
                enum.value.add(name=value_name, number=number)
        for field_name, number, label, kind, type_name, default in fields:
            field = message.field.add(name=field_name, number=number, label=label, type=kind)
            if type_name is not None:
                field.type_name = f".{PACKAGE}.{type_name}"
            if default is not None:
                field.default_value = default
    return fd


_POOL = descriptor_pool.DescriptorPool()
_FILE = _POOL.Add(file_descriptor())


def _message_class(name: str) -> type:
    return message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"{PACKAGE}.{name}"))


EgmHeader = _message_class("EgmHeader")
EgmPose = _message_class("EgmPose")
EgmPlanned = _message_class("EgmPlanned")
EgmFeedBack = _message_class("EgmFeedBack")
EgmRobot = _message_class("EgmRobot")
EgmSensor = _message_class("EgmSensor")

__all__ = ["EgmFeedBack", "EgmHeader", "EgmPlanned", "EgmPose", "EgmRobot", "EgmSensor", "file_descriptor"]
