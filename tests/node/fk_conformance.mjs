// Runs the example clients' forward kinematics (examples/node/fk.js, written only from docs/contract.md, with
// no pegtwin code) over a pose stream in its JSON view, so the test can hold it to pegtwin's own.
// Usage: node fk_conformance.mjs STREAM.json  (a JSON view: {"scene": Scene, "poses": [Pose, ...]})
// Prints [[x, y, z] per joint] per pose as JSON.
import { readFileSync } from 'node:fs';
import { jointPositions } from '../../examples/node/fk.js';

const { scene, poses } = JSON.parse(readFileSync(process.argv[2], 'utf8'));
const result = poses.map((pose) => {
  const rotations = Buffer.from(pose.rotations, 'base64');  // standard base64 in the JSON view
  if (rotations.length !== 16 * scene.skeleton.joints.length) throw new Error('rotations do not fit the skeleton');
  return jointPositions(scene, { ...pose, rotations });
});
console.log(JSON.stringify(result));
