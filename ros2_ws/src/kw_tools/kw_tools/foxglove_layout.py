"""The stack's Foxglove layout, ``docs/foxglove/kw_walker.json`` (written by scripts/gen_reference.py).

The file is in the form Foxglove exports a layout and imports it ("Layouts", "Import from
file..."): ``configById`` (each panel's settings, by panel id ``Type!name``), ``layout`` (the
split tree of panel ids), ``globalVariables``, ``userNodes``, ``playbackConfig``. Its panels:

* a 3D view, fixed frame ``world``, following the hip: the robot model from
  ``/robot_description`` (a URDF layer whose joints take ``/joint_states``; where the robot stands
  comes from ``/tf``), and the markers of ``/walker/markers``;
* the four joint angles of ``/joint_states`` against time (names and order: kw_contract.joints);
* the controller's state machine, its arming and link, and its two clutches as state transitions;
* the gait events, as raw messages.

Topic names are those of a stack in the root namespace (kw_contract.topics resolved there).
"""
from __future__ import annotations

from typing import Any

from kw_contract import frames, topics
from kw_contract.joints import JOINT_NAMES

# Frames of the 3D view: the world the walker walks in, and the URDF's root link (kw_contract.frames).
FIXED_FRAME = frames.WORLD
ROBOT_ROOT = frames.HIP
# The live plots' width (s of receive time).
PLOT_WINDOW = 10.0


def _topic(topic: topics.Topic) -> str:
    return topics.resolve(topic.name)


def _three_d() -> dict[str, Any]:
    return {
        "foxglovePanelTitle": "walker",
        "followTf": ROBOT_ROOT,
        "followMode": "follow-position",
        "fixedFrame": FIXED_FRAME,
        "scene": {"transforms": {"showLabel": False}},
        "transforms": {},
        "topics": {_topic(topics.WALKER_MARKERS): {"visible": True}},
        "layers": {
            "grid": {"layerId": "foxglove.Grid", "instanceId": "grid", "label": "Grid", "visible": True,
                     "frameId": FIXED_FRAME, "size": 10, "divisions": 20, "lineWidth": 1, "color": "#248eff",
                     "position": [0, 0, 0], "rotation": [0, 0, 0], "order": 1},
            "walker": {"layerId": "foxglove.Urdf", "instanceId": "walker", "label": "kneed walker", "visible": True,
                       "sourceType": "topic", "topic": _topic(topics.ROBOT_DESCRIPTION), "url": "", "filePath": "",
                       "parameter": "", "framePrefix": "", "controlMode": "jointStates",
                       "jointStatesTopic": _topic(topics.JOINT_STATES), "displayMode": "auto",
                       "fallbackColor": "#ffffff", "order": 2},
        },
        "cameraState": {"perspective": True, "distance": 2.5, "phi": 75, "thetaOffset": 90,
                        "targetOffset": [0, 0, 0], "target": [0, 0, 0], "targetOrientation": [0, 0, 0, 1],
                        "fovy": 45, "near": 0.01, "far": 1000},
    }


def _series(value: str, label: str) -> dict[str, Any]:
    return {"value": value, "label": label, "enabled": True, "timestampMethod": "receiveTime"}


def _joint_plot() -> dict[str, Any]:
    joints = _topic(topics.JOINT_STATES)
    return {
        "foxglovePanelTitle": "joint angles (rad)",
        "paths": [_series(f"{joints}.position[{i}]", name) for i, name in enumerate(JOINT_NAMES)],
        "showLegend": True, "legendDisplay": "floating", "showXAxisLabels": True, "showYAxisLabels": True,
        "isSynced": True, "xAxisVal": "timestamp", "followingViewWidth": PLOT_WINDOW,
    }


def _controller() -> dict[str, Any]:
    state = _topic(topics.CONTROLLER_STATE)
    return {
        "foxglovePanelTitle": "controller",
        "paths": [_series(f"{state}.fsm_state", "state machine"), _series(f"{state}.armed", "armed"),
                  _series(f"{state}.link_up", "board link"),
                  _series(f"{state}.clutch_engaged[0]", "inner clutch engaged"),
                  _series(f"{state}.clutch_engaged[1]", "outer clutch engaged")],
        "isSynced": True, "showPoints": True,
    }


def _events() -> dict[str, Any]:
    return {"foxglovePanelTitle": "gait events", "topicPath": _topic(topics.WALKER_EVENTS),
            "diffEnabled": False, "diffMethod": "custom", "diffTopicPath": "", "showFullMessageForDiff": False,
            "expansion": "all"}


def layout() -> dict[str, Any]:
    """The layout, as Foxglove's layout JSON."""
    return {
        "configById": {
            "3D!walker": _three_d(),
            "Plot!joints": _joint_plot(),
            "StateTransitions!controller": _controller(),
            "RawMessages!events": _events(),
        },
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {
            "direction": "row", "splitPercentage": 55, "first": "3D!walker",
            "second": {
                "direction": "column", "splitPercentage": 40, "first": "Plot!joints",
                "second": {"direction": "column", "splitPercentage": 45, "first": "StateTransitions!controller",
                           "second": "RawMessages!events"},
            },
        },
    }

