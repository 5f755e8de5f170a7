"""config/vo.yaml and config/learner.yaml list every parameter with the code's defaults."""

from __future__ import annotations

import pytest
import yaml

from cvo_ros.nodes.params import LearnerParams, VoParams, build, defaults
from graph_tools import REPO


def _flat(tree, prefix=""):
    for k, v in tree.items():
        if isinstance(v, dict):
            yield from _flat(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


@pytest.mark.parametrize("cls,node,file", [(VoParams, "vo_node", "vo.yaml"), (LearnerParams, "learner_node", "learner.yaml")])
def test_parameter_file_mirrors_the_defaults(cls, node, file):
    doc = yaml.safe_load((REPO / "config" / file).read_text())
    flat = dict(_flat(doc[node]["ros__parameters"]))
    assert flat == defaults(cls)
    assert build(cls, flat) == cls()


def test_build_reads_nested_topic_overrides():
    p = build(VoParams, {"threads": 2, "topics.rgb": "camera/color"})
    assert p.threads == 2 and p.topics.rgb == "camera/color" and p.topics.depth == VoParams().topics.depth
