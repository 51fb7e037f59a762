"""The protocol registry: plugins by name (built-in table and the ``rangebench.protocols``
entry points), only the one asked for imported; a scene's ``protocol:`` key; two
claimants of one scene are an error naming both; a third-party protocol installed as an
entry point runs place + eval without any rangebench file knowing it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rangebench import protocols
from rangebench.errors import RangebenchError
from tests.helpers.golden_runs import GOLDEN_PARK

ROOT = Path(__file__).resolve().parents[2]


class _Claims(protocols.Protocol):
    def applies_to(self, scene_config) -> bool:
        return getattr(scene_config, "name", "") == "contested"


class Alpha(_Claims):
    name = "alpha"


class Beta(_Claims):
    name = "beta"


@pytest.fixture
def claimants():
    protocols.register(Alpha())
    protocols.register(Beta())
    yield
    protocols.unregister("alpha")
    protocols.unregister("beta")


def _scene(tmp_path: Path, name: str, extra: str = ""):
    from rangebench.scenes import load_scene_config

    p = tmp_path / f"{name}.yaml"
    p.write_text(GOLDEN_PARK.replace("name: goldenpark", f"name: {name}") + extra)
    return load_scene_config(str(p))


def test_two_claimants_are_an_error_naming_both(claimants, tmp_path):
    with pytest.raises(RangebenchError, match=r"contested: protocols 'alpha' and 'beta' both claim this scene"):
        protocols.for_scene(_scene(tmp_path, "contested"))
    # the scene's protocol key settles it
    assert protocols.for_scene(_scene(tmp_path, "contested", "protocol: beta\n")).name == "beta"
    assert protocols.for_scene(_scene(tmp_path, "quiet")).name == "park"  # nobody claims it: the default


def test_protocol_key_of_a_scene(tmp_path):
    assert _scene(tmp_path, "plain").protocol is None
    assert protocols.for_scene(_scene(tmp_path, "r", "protocol: resort\n")).name == "resort"
    with pytest.raises(RangebenchError, match=r"protocol: expected one of park, resort, got 'robot'"):
        _scene(tmp_path, "bad", "protocol: robot\n")


def test_a_scene_naming_its_protocol_keeps_its_footage_cache(tmp_path):
    assert _scene(tmp_path, "same").digest() == _scene(tmp_path, "same", "protocol: park\n").digest()


def test_only_the_plugin_asked_for_is_imported():
    code = ("import sys\nfrom rangebench import protocols\n"
            "assert protocols.names() == ['park', 'resort']\n"
            "assert not any(m in sys.modules for m in ('rangebench.protocols.park', 'rangebench.protocols.resort'))\n"
            "assert protocols.get('resort').name == 'resort'\n"
            "print('rangebench.protocols.park' in sys.modules, 'rangebench.protocols.resort' in sys.modules)\n")
    r = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["False", "True"]


ECHO = '''
from dataclasses import dataclass, field

from rangebench.protocols.park import Park


@dataclass(frozen=True)
class EchoOptions:
    loudness: int = field(default=1, metadata={"help": "Echo: how loud."})


class Echo(Park):
    """Park's placement and scoring, its characters reported as the series 'echo'."""

    name = "echo"
    default = False
    options_type = EchoOptions

    def rows(self, run, tracked, frames, iou_min):
        scored = super().rows(run, tracked, frames, iou_min)
        scored.rows = [dict(r, source="echo") for r in scored.rows]
        return scored
'''

THIRD_PARTY_RUN = '''
import json, sys
from pathlib import Path
from rangebench import EvalOptions, PlaceConfig, eval_run, place_run, protocols

assert "echo" in protocols.names() and "echo_protocol" not in sys.modules  # known by name, not imported
root = Path(sys.argv[1])
from rangebench.commands.place import place_config, protocol_option_fields
assert [p for p, _ in protocol_option_fields()["loudness"]] == ["echo"]  # its options are place flags
base = dict(scene=str(root / "echoscene.yaml"), seed=0, sequences=1, sequence_length=4, characters=2, cutouts=0,
            body="mannequin", size=None, cutout_source="real", motions=None, with_none=False, range_m=None)
assert place_config(**base, loudness=3).protocol_options == {"echo": {"loudness": 3}}
run = place_run(PlaceConfig(scene=str(root / "echoscene.yaml"), seed=0, sequences=1, sequence_length=4,
                            characters=2, cutouts=0, body="mannequin", size=(384, 216),
                            protocol_options={"echo": {"loudness": 3}}), root / "run")
(root / "none.json").write_text("[]")
report = eval_run(EvalOptions(run=run.path, detections_file=root / "none.json", rerun=False, intent=False, n_boot=20))
print(json.dumps({"place": run.protocol, "eval": report.protocol, "series": sorted(report.ranges),
                  "module": type(protocols.get("echo")).__module__}))
'''


def test_a_third_party_protocol_registers_through_the_entry_point(tmp_path):
    """A package outside rangebench (its module and dist-info metadata on the path)
    declares ``echo`` in the entry-point group; a scene names it; place and eval run it."""
    site = tmp_path / "site"
    (site / "echo_protocol-0.1.dist-info").mkdir(parents=True)
    (site / "echo_protocol.py").write_text(ECHO)
    (site / "echo_protocol-0.1.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: echo-protocol\n"
                                                                   "Version: 0.1\n")
    (site / "echo_protocol-0.1.dist-info" / "entry_points.txt").write_text(
        "[rangebench.protocols]\necho = echo_protocol:Echo\n")
    (tmp_path / "echoscene.yaml").write_text(GOLDEN_PARK.replace("name: goldenpark", "name: echoscene")
                                             + "protocol: echo\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(site)]),
           "RANGEBENCH_FOOTAGE": str(tmp_path / "footage")}
    r = subprocess.run([sys.executable, "-c", THIRD_PARTY_RUN, str(tmp_path)], env=env, cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got == {"place": "echo", "eval": "echo", "series": ["echo"], "module": "echo_protocol"}
    assert json.loads((tmp_path / "run" / "manifest.json").read_text())["protocol"] == "echo"


def test_place_config_fingerprints_and_documents_are_those_of_earlier_releases():
    """A run folder placed before protocols had options resumes: the default config and a
    Resort one hash as they did when ``resort_intents`` / ``resort_seconds`` were fields
    (values recorded from that release), and their documents read back."""
    from dataclasses import asdict

    from rangebench.place import PlaceConfig
    from rangebench.protocols.catalog import FLAT_OPTIONS
    from rangebench.protocols.resort import ResortOptions

    assert asdict(ResortOptions()) == FLAT_OPTIONS["resort"]
    assert PlaceConfig().fingerprint() == "20d7041312d600b5"
    resort = PlaceConfig(protocol_options={"resort": {"intents": 2, "seconds": 0.4}})
    assert resort.fingerprint() == "09562e570d79f92a"
    assert PlaceConfig(scene="resort", with_none=True, seed=3,
                       protocol_options={"resort": {"intents": 11}}).fingerprint() == "0c81c1c8f2937b35"
    old = {"body": "anny", "characters": 10, "crf": 20, "cutout_source": "real", "cutouts": 2, "preset": "veryfast",
           "resort_intents": 2, "resort_seconds": 0.4, "scene": "park", "seed": 0, "sequence_length": None,
           "sequences": None, "size": [384, 216]}
    back = PlaceConfig.from_dict(old)
    assert back.protocol_options == {"resort": {"intents": 2, "seconds": 0.4}} and back.size == (384, 216)
    assert back.to_dict() == old and PlaceConfig.from_dict(PlaceConfig().to_dict()) == PlaceConfig()
    # another protocol's options sit under protocol_options and change the fingerprint
    claimed = PlaceConfig(protocol_options={"park": {"x": 1}})
    assert claimed.to_dict()["protocol_options"] == {"park": {"x": 1}}
    assert claimed.fingerprint() != PlaceConfig().fingerprint()
    assert PlaceConfig.from_dict(claimed.to_dict()) == claimed
    with pytest.raises(RangebenchError, match="park.x: protocol 'park' takes no options"):
        protocols.get("park").options(claimed)
