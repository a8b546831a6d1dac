// Forward kinematics of docs/contract.md, shared by the Node and browser examples (plain ES module).
export const qmul = (a, b) => [
  a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1],
  a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0],
  a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3],
  a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2],
];

export const rotate = (q, v) => {
  const r = qmul(qmul(q, [v[0], v[1], v[2], 0]), [-q[0], -q[1], -q[2], q[3]]);
  return [r[0], r[1], r[2]];
};

// World position of every joint: rotations are float32 little-endian x, y, z, w, 16 bytes a joint.
export function jointPositions(scene, pose) {
  const joints = scene.skeleton.joints;
  const bytes = pose.rotations;
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const local = joints.map((_, i) => [0, 4, 8, 12].map((o) => view.getFloat32(16 * i + o, true)));
  const rot = [qmul(pose.root_rot, local[0])];
  const pos = [pose.root_pos];
  for (let i = 1; i < joints.length; i++) {
    const p = joints[i].parent;
    rot.push(qmul(rot[p], local[i]));
    const d = rotate(rot[p], joints[i].offset);
    pos.push([pos[p][0] + d[0], pos[p][1] + d[1], pos[p][2] + d[2]]);
  }
  return pos;
}

// Follows one game: prints moves and the hand at each grab through `print`; calls `done` after the last pose.
export function twinClient(client, { gameId, score, encode, decode, print, done }) {
  const root = 'pegtwin/v1';
  let scene = null;
  client.on('message', (topic, payload) => {
    if (payload.length === 0) return;
    const m = decode(payload);
    if (m.type === 'pegtwin.scene') scene = m;
    else if (m.type === 'pegtwin.move') {
      print(`move ${m.seq}: ${m.from_cell} -> ${m.to_cell} over ${m.over_cell}, ${m.pegs_left} pegs left`);
    } else if (m.type === 'pegtwin.pose' && scene) {
      for (const e of m.events) {
        if (e.kind !== 'grab') continue;
        const hand = scene.skeleton.joints.findIndex((j) => j.name === scene.skeleton.hands[0]);
        const [x, y, z] = jointPositions(scene, m)[hand];
        print(`grab peg ${e.peg} at cell ${e.cell}: hand at ${x.toFixed(4)} ${y.toFixed(4)} ${z.toFixed(4)}`);
      }
      if (m.last) done(0);
    } else if (m.type === 'pegtwin.game_status' && m.phase === 'failed') {
      print(`game failed: ${m.error}`);
      done(1);
    }
  });
  const topics = { [`${root}/scene`]: { qos: 1 }, [`${root}/games/${gameId}/moves`]: { qos: 1 },
    [`${root}/games/${gameId}/pose`]: { qos: 0 }, [`${root}/games/${gameId}/status`]: { qos: 1 } };
  client.subscribe(topics, (err) => {  // subscribed before the request, so no move is missed
    if (err) { print(`subscribe failed: ${err}`); done(1); return; }
    if (score == null) return;
    const request = { type: 'pegtwin.game_request', version: 1, ts: Date.now() / 1000, game_id: gameId,
      score, realtime: false, fps: 30 };
    client.publish(`${root}/requests/game`, encode(request), { qos: 1 });
  });
}
