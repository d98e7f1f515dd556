import json
import math
import re
import shutil
import subprocess

import pytest
from dmr_common.topics import TOPICS, VELOCITY_ESTIMATE

from dmr_bringup.layout import BAND, HERE, SHIPPED, layout_json
from dmr_bringup.viewer_node import SCENE_CHANNEL, TRANSFORMS_CHANNEL


def test_the_shipped_layout_is_what_the_builder_makes():
    assert SHIPPED.read_text() == layout_json(), "run: python -m dmr_bringup.layout"


def test_every_topic_the_layout_shows_exists():
    layout = json.loads(SHIPPED.read_text())
    text = json.dumps(layout["content"])
    shown = set(re.findall(r'"(/[a-z_/]+?)(?:\.|")', text))
    known = set(TOPICS) | {SCENE_CHANNEL, TRANSFORMS_CHANNEL, BAND}
    assert shown and shown <= known, shown - known
    script = layout["userScripts"]["estimate_band"]["sourceCode"]
    assert f'inputs = ["{VELOCITY_ESTIMATE.name}"]' in script and f'output = "{BAND}"' in script


@pytest.mark.skipif(shutil.which("node") is None, reason="needs Node.js")
def test_the_band_script_gives_the_estimate_plus_minus_two_sigma(tmp_path):
    module = tmp_path / "band.mjs"
    module.write_text((HERE / "estimate_band.ts").read_text())  # plain JavaScript, valid TypeScript
    covariance = [0.0] * 36
    covariance[0], covariance[35] = 0.0004, 0.09
    event = {"message": {"twist": {"twist": {"linear": {"x": 0.2}, "angular": {"z": -0.5}}, "covariance": covariance}}}
    call = f"import s from {json.dumps(str(module))}; console.log(JSON.stringify(s({json.dumps(event)})))"
    out = subprocess.run(["node", "--input-type=module", "-e", call], capture_output=True, text=True, timeout=60, check=True)
    band = json.loads(out.stdout)
    assert band["v"] == 0.2 and band["v_low"] == pytest.approx(0.2 - 2 * 0.02) and band["v_high"] == pytest.approx(0.24)
    assert band["w_low"] == pytest.approx(-0.5 - 2 * math.sqrt(0.09)) and band["w_high"] == pytest.approx(-0.5 + 0.6)
