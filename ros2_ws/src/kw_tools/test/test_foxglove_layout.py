"""The Foxglove layout on its own (no ROS): every setting it writes is one that Foxglove's layout
schema names (foxglove-sdk's layout classes are generated from that schema), its split tree holds
each panel once, and its joint plot follows kw_contract's joint order."""
from __future__ import annotations

import foxglove.layouts as fl

from kw_contract.joints import JOINT_NAMES
from kw_tools.foxglove_layout import layout

# The custom title of a panel, which an exported layout keeps in the panel's settings (the
# programmatic schema has it beside them instead).
TITLE = "foxglovePanelTitle"


def _known(model) -> set[str]:
    """The settings a layout class of the SDK writes (its JSON keys)."""
    return set(model._to_dict())


def _leaves(node) -> list[str]:
    return [node] if isinstance(node, str) else _leaves(node["first"]) + _leaves(node["second"])


def test_every_setting_is_one_foxglove_s_schema_names():
    panels = layout()["configById"]
    for panel, model in {"3D!walker": fl.ThreeDeeConfig(), "Plot!joints": fl.PlotConfig(),
                         "StateTransitions!controller": fl.StateTransitionsConfig(),
                         "RawMessages!events": fl.RawMessagesConfig()}.items():
        assert set(panels[panel]) - {TITLE} <= _known(model), panel
    view = panels["3D!walker"]
    assert set(view["cameraState"]) <= _known(fl.ThreeDeeCameraState())
    assert set(view["scene"]) <= _known(fl.BaseRendererSceneSettings())
    assert set(view["scene"]["transforms"]) <= _known(fl.BaseRendererTransforms())
    layers = {layer["layerId"]: layer for layer in view["layers"].values()}
    assert set(layers) == {"foxglove.Grid", "foxglove.Urdf"}
    assert set(layers["foxglove.Grid"]) <= _known(fl.BaseRendererGridLayerSettings())
    assert set(layers["foxglove.Urdf"]) <= _known(fl.BaseRendererUrdfLayerSettings())
    assert all(set(settings) <= _known(fl.BaseRendererRosMarkerTopicSettings()) for settings in view["topics"].values())
    assert all(set(path) <= _known(fl.PlotSeries()) for path in panels["Plot!joints"]["paths"])
    assert all(set(path) <= _known(fl.StateTransitionsSeries()) for path in panels["StateTransitions!controller"]["paths"])


def test_the_split_tree_holds_each_panel_once_and_the_plot_follows_the_joint_order():
    data = layout()
    assert sorted(_leaves(data["layout"])) == sorted(data["configById"])
    paths = data["configById"]["Plot!joints"]["paths"]
    assert [(p["label"], p["value"]) for p in paths] == [
        (name, f"/joint_states.position[{i}]") for i, name in enumerate(JOINT_NAMES)]
    urdf = next(layer for layer in data["configById"]["3D!walker"]["layers"].values() if layer["layerId"] == "foxglove.Urdf")
    assert (urdf["sourceType"], urdf["topic"], urdf["jointStatesTopic"]) == ("topic", "/robot_description", "/joint_states")
