// Forward kinematics written only from docs/contract.md ("Forward kinematics" and "Byte layout of
// Pose.rotations"), with no pegtwin code: a client in another language must be able to do the same.
// Usage: node fk_conformance.mjs STREAM.json  (a JSON view: {"scene": Scene, "poses": [Pose, ...]})
// Prints [[x, y, z] per joint] per pose as JSON.
import { readFileSync } from 'node:fs';

const mul = (a, b) => [  // Hamilton product, x y z w
  a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1],
  a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0],
  a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3],
  a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2],
];
const rotate = (q, v) => {  // q * (v, 0) * conj(q)
  const r = mul(mul(q, [v[0], v[1], v[2], 0]), [-q[0], -q[1], -q[2], q[3]]);
  return [r[0], r[1], r[2]];
};

function decodeRotations(base64, joints) {
  const bytes = Buffer.from(base64, 'base64');  // standard base64 in the JSON view
  if (bytes.length !== 16 * joints) throw new Error(`rotations: ${bytes.length} bytes for ${joints} joints`);
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const out = [];
  for (let i = 0; i < joints; i++) {
    out.push([0, 4, 8, 12].map((o) => view.getFloat32(16 * i + o, true)));
  }
  return out;
}

const { scene, poses } = JSON.parse(readFileSync(process.argv[2], 'utf8'));
const joints = scene.skeleton.joints;
const result = poses.map((pose) => {
  const local = decodeRotations(pose.rotations, joints.length);
  const rot = [mul(pose.root_rot, local[0])];
  const pos = [pose.root_pos];
  for (let i = 1; i < joints.length; i++) {
    const p = joints[i].parent;
    rot.push(mul(rot[p], local[i]));
    const d = rotate(rot[p], joints[i].offset);
    pos.push([pos[p][0] + d[0], pos[p][1] + d[1], pos[p][2] + d[2]]);
  }
  return pos;
});
console.log(JSON.stringify(result));
