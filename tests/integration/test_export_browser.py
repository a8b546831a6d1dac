"""three.js's GLTFLoader, in headless Chromium, loads an exported game and plays it, and loads the gateway's avatar.

The page is on the gateway's own origin: three.js is the viewer's vendored copy
(``/static/vendor``), the avatar is the gateway's real ``GET /avatar.glb``, and
only the loader (npm ``three`` of the same version, ``tests/node``) and the
exported game file are handed to the page by the test.
"""

from __future__ import annotations

import json
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pegtwin.cli import main
from pegtwin.gateway.service import GatewayService
from pegtwin.kinematics import Rig, unpack_rotations

from ..export_game import RecordedGame
from .gateway_feed import running_gateway

pytestmark = [pytest.mark.integration, pytest.mark.browser, pytest.mark.slow]

THREE = Path(__file__).resolve().parents[1] / "node" / "node_modules" / "three"
VENDORED_THREE = "0.170.0"  # gateway/static/vendor/README.md: the loader must be of the same release

PAGE = """<!doctype html><html><head><meta charset="utf-8">
<script type="importmap">{"imports": {"three": "/static/vendor/three.module.min.js"}}</script>
</head><body><script type="module">
import * as THREE from 'three';
import { GLTFLoader } from '/export-test/jsm/loaders/GLTFLoader.js';

function positions(root) {
  root.updateMatrixWorld(true);
  const out = {};
  root.traverse((n) => { if (n.name) out[n.name] = n.getWorldPosition(new THREE.Vector3()).toArray(); });
  return out;
}

window.exportTest = async (times) => {
  const loader = new GLTFLoader();
  const game = await loader.loadAsync('/export-test/game.glb');
  const avatar = await loader.loadAsync('/avatar.glb');
  const renderer = new THREE.WebGLRenderer();
  renderer.setSize(320, 240);
  document.body.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.add(game.scene, new THREE.HemisphereLight(0xffffff, 0x555555, 2.5));
  const camera = new THREE.PerspectiveCamera(40, 320 / 240, 0.1, 100);
  camera.position.set(4, 5, 7);
  camera.lookAt(0, 0.5, 0);
  const clip = game.animations[0];
  const mixer = new THREE.AnimationMixer(game.scene);
  const action = mixer.clipAction(clip);
  action.timeScale = 10;  // a few seconds of the game in the frames below
  action.play();
  const pelvis = game.scene.getObjectByName('pelvis');
  const start = pelvis.getWorldPosition(new THREE.Vector3());
  let frames = 0;
  let last = null;
  await new Promise((done) => {
    const tick = (now) => {
      mixer.update(last === null ? 0 : (now - last) / 1000);
      last = now;
      renderer.render(scene, camera);
      if (++frames < 60) requestAnimationFrame(tick); else done();
    };
    requestAnimationFrame(tick);
  });
  const played = { frames, time: action.time, moved: pelvis.getWorldPosition(new THREE.Vector3()).distanceTo(start) };
  action.reset();
  action.timeScale = 1;
  action.setLoop(THREE.LoopOnce);
  action.clampWhenFinished = true;
  action.play();
  const samples = times.map((t) => { mixer.setTime(t); return positions(game.scene); });
  return { duration: clip.duration, clips: game.animations.length, tracks: clip.tracks.length, played, samples,
           avatar: positions(avatar.scene), avatarClips: avatar.animations.length,
           webgl: renderer.getContext() !== null };
};
window.exportReady = true;
</script></body></html>"""


@pytest.fixture
def page(open_page: Callable[..., Any]) -> Any:
    return open_page(400, 300)


def test_gltf_loader_loads_and_plays_an_exported_game(broker_url: str, page: Any, recorded_game: RecordedGame,
                                                     tmp_path: Path, artifacts: Path) -> None:
    if not (THREE / "examples" / "jsm" / "loaders" / "GLTFLoader.js").is_file():
        pytest.fail(f"three.js is not installed for the tests: npm ci --prefix {THREE.parents[1]}")
    version = json.loads((THREE / "package.json").read_text())["version"]
    assert version == VENDORED_THREE, f"tests/node has three {version}, the viewer vendors {VENDORED_THREE}"
    glb = tmp_path / "game.glb"
    assert main(["export", str(recorded_game.path), "--out", str(glb)]) == 0

    poses = recorded_game.poses
    held = [k for k, p in enumerate(poses) if p.held_peg is not None]
    grabs = [k for k, p in enumerate(poses) if any(e.kind == "grab" for e in p.events)]
    picked = sorted(set(grabs) | set(held[::7]) | set(range(0, len(poses), 15)) | {len(poses) - 1})
    times = [poses[k].t - poses[0].t for k in picked]

    with running_gateway(broker_url, {}) as gateway:
        _serve_test_files(page, gateway, glb)
        with urllib.request.urlopen(gateway.url + "/avatar.glb", timeout=10) as r:
            assert r.headers["Content-Type"] == "model/gltf-binary" and r.read(4) == b"glTF"
        page.goto(gateway.url + "/export-test/page.html")
        page.wait_for_function("window.exportReady === true", timeout=15_000)
        result = page.evaluate("(times) => window.exportTest(times)", times)
        page.locator("canvas").screenshot(path=str(artifacts / "export_game_threejs.png"))  # for a person to look at
    assert not page.errors, page.errors

    # it plays: frames went by, the clip's time advanced and the avatar moved
    assert result["webgl"] and result["played"]["frames"] == 60
    assert result["played"]["time"] > 1.0 and result["played"]["moved"] > 0.05, result["played"]
    game_seconds = poses[-1].t - poses[0].t
    assert result["clips"] == 1 and abs(result["duration"] - game_seconds) < 1e-4

    scene = recorded_game.scene
    rig = Rig(scene.skeleton)
    hands = scene.skeleton.hands
    lift = np.array([0.0, scene.board.peg_height, 0.0])
    worst = carried = 0.0
    for k, sample in zip(picked, result["samples"], strict=True):
        pose = poses[k]
        want, _ = rig.forward(pose.root_pos, pose.root_rot, unpack_rotations(pose.rotations, len(rig)))
        got = np.array([sample[n] for n in rig.names])
        worst = max(worst, float(np.abs(got - want).max()))
        if pose.held_peg is not None:
            peg = np.asarray(sample[f"peg_{pose.held_peg}"])
            gap = min(float(np.linalg.norm(peg + lift - np.asarray(sample[h]))) for h in hands)
            carried = max(carried, gap)
    assert worst < 0.001, worst  # three.js poses the joints where Rig.forward has them
    assert carried < 0.01, carried  # a carried peg's node is at the hand, at each grab and while held

    # the gateway's avatar: every joint a node, standing in the rest pose, no animation
    rest, _ = rig.forward(scene.skeleton.joints[0].offset, [0.0, 0.0, 0.0, 1.0], np.tile([0.0, 0, 0, 1], (len(rig), 1)))
    assert result["avatarClips"] == 0
    assert np.abs(np.array([result["avatar"][n] for n in rig.names]) - rest).max() < 1e-5


def _serve_test_files(page: Any, gateway: GatewayService, glb: Path) -> None:
    """Hand the page its test page, the npm loader and the exported file; everything else is the gateway's."""
    jsm = THREE / "examples" / "jsm"

    def handle(route: Any) -> None:
        path = route.request.url.split("/export-test/", 1)[1]
        if path == "page.html":
            route.fulfill(status=200, content_type="text/html", body=PAGE)
        elif path == "game.glb":
            route.fulfill(status=200, content_type="model/gltf-binary", body=glb.read_bytes())
        elif path.startswith("jsm/") and (jsm / path[4:]).resolve().is_relative_to(jsm.resolve()):
            route.fulfill(status=200, content_type="text/javascript", body=(jsm / path[4:]).read_bytes())
        else:
            route.fulfill(status=404, body="")

    page.route(gateway.url + "/export-test/**", handle)
