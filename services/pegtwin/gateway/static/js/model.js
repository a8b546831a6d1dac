// Pure logic of the viewer (no DOM, no WebGL): forward kinematics, the board as the avatar has played it,
// and the playout clock. Kept apart so node can check it against the Python implementation.

// ---------------------------------------------------------------- quaternions (x, y, z, w)
export function qmul(a, ai, b, bi, out, oi) {
  const ax = a[ai], ay = a[ai + 1], az = a[ai + 2], aw = a[ai + 3];
  const bx = b[bi], by = b[bi + 1], bz = b[bi + 2], bw = b[bi + 3];
  out[oi] = aw * bx + ax * bw + ay * bz - az * by;
  out[oi + 1] = aw * by - ax * bz + ay * bw + az * bx;
  out[oi + 2] = aw * bz + ax * by - ay * bx + az * bw;
  out[oi + 3] = aw * bw - ax * bx - ay * by - az * bz;
}

// v + w*t + q x t with t = 2 q x v (q unit), written into out[oi..oi+2]
export function qrot(q, qi, vx, vy, vz, out, oi) {
  const x = q[qi], y = q[qi + 1], z = q[qi + 2], w = q[qi + 3];
  const tx = 2 * (y * vz - z * vy), ty = 2 * (z * vx - x * vz), tz = 2 * (x * vy - y * vx);
  out[oi] = vx + w * tx + (y * tz - z * ty);
  out[oi + 1] = vy + w * ty + (z * tx - x * tz);
  out[oi + 2] = vz + w * tz + (x * ty - y * tx);
}

// Shortest-arc normalised lerp of quaternion arrays (enough between frames 1/60 s apart).
export function nlerpAll(a, b, t, out) {
  for (let i = 0; i < a.length; i += 4) {
    const dot = a[i] * b[i] + a[i + 1] * b[i + 1] + a[i + 2] * b[i + 2] + a[i + 3] * b[i + 3];
    const s = dot < 0 ? -1 : 1;
    let n = 0;
    for (let k = 0; k < 4; k++) {
      const v = a[i + k] * (1 - t) + s * b[i + k] * t;
      out[i + k] = v;
      n += v * v;
    }
    n = Math.sqrt(n) || 1;
    for (let k = 0; k < 4; k++) out[i + k] /= n;
  }
  return out;
}

// Pose.rotations: little-endian float32 xyzw per joint (Scene.rotation_layout "xyzw-float32-le").
export function decodeRotations(bytes, joints) {
  if (bytes.byteLength !== joints * 16) {
    throw new Error(`rotations hold ${bytes.byteLength} bytes, skeleton needs ${joints * 16}`);
  }
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const out = new Float64Array(joints * 4);
  for (let i = 0; i < joints * 4; i++) out[i] = view.getFloat32(i * 4, true);
  return out;
}

// The skeleton of a Scene message as flat arrays.
export function makeRig(skeleton) {
  const n = skeleton.joints.length;
  const parents = new Int32Array(n);
  const offsets = new Float64Array(n * 3);
  skeleton.joints.forEach((j, i) => {
    parents[i] = j.parent;
    offsets.set(j.offset, i * 3);
  });
  return { n, parents, offsets, names: skeleton.joints.map((j) => j.name) };
}

// World joint positions (n*3) and rotations (n*4), like pegtwin.kinematics.Rig.forward:
// joint 0's local rotation applies on top of the root rotation; its offset is ignored.
export function forward(rig, rootPos, rootRot, local, pos, rot) {
  pos = pos || new Float64Array(rig.n * 3);
  rot = rot || new Float64Array(rig.n * 4);
  qmul(rootRot, 0, local, 0, rot, 0);
  pos[0] = rootPos[0]; pos[1] = rootPos[1]; pos[2] = rootPos[2];
  for (let i = 1; i < rig.n; i++) {
    const p = rig.parents[i];
    qmul(rot, p * 4, local, i * 4, rot, i * 4);
    qrot(rot, p * 4, rig.offsets[i * 3], rig.offsets[i * 3 + 1], rig.offsets[i * 3 + 2], pos, i * 3);
    pos[i * 3] += pos[p * 3]; pos[i * 3 + 1] += pos[p * 3 + 1]; pos[i * 3 + 2] += pos[p * 3 + 2];
  }
  return { pos, rot };
}

// ---------------------------------------------------------------- the board as played
// Pegs are named by their starting cell (as PlanEvent.peg and Pose.held_peg name them).
// occupancy: Map cell -> peg id.
export function boardAfter(start, moves, k) {
  const occ = new Map(start.map((c) => [c, c]));
  for (let i = 0; i < k && i < moves.length; i++) {
    const m = moves[i];
    if (!m) break;
    const peg = occ.get(m.from_cell);
    occ.delete(m.from_cell);
    occ.delete(m.over_cell);
    occ.set(m.to_cell, peg === undefined ? m.from_cell : peg);
  }
  return occ;
}

// What the avatar has done so far: moves completed, and the events of the move in progress.
export class Playback {
  constructor() { this.reset([]); }

  reset(start) {
    this.start = start.slice();
    this.completed = 0; // moves fully played
    this.seq = 0; // move being played
    this.events = []; // events of move `seq` seen so far
    this.last = false;
  }

  // Fold one pose (in frame order) into the playback; `movesKnown` is how many moves the solver has sent.
  advance(pose, movesKnown) {
    if (pose.seq > this.seq) {
      this.completed = Math.max(this.completed, pose.seq - 1);
      this.seq = pose.seq;
      this.events = [];
    }
    for (const ev of pose.events || []) {
      this.events.push(ev);
      const kinds = new Set(this.events.map((e) => e.kind));
      if (this.seq > 0 && kinds.has('release') && kinds.has('remove')) {
        this.completed = Math.max(this.completed, this.seq);
      }
    }
    if (pose.last) {
      this.last = true;
      this.completed = Math.max(this.completed, movesKnown);
    }
  }

  occupancy(moves) {
    const occ = boardAfter(this.start, moves, this.completed);
    if (this.seq > this.completed) {
      for (const ev of this.events) {
        if (ev.kind === 'release') {
          for (const [cell, peg] of occ) if (peg === ev.peg) occ.delete(cell);
          occ.set(ev.cell, ev.peg);
        } else if (ev.kind === 'remove') {
          for (const [cell, peg] of occ) if (peg === ev.peg) occ.delete(cell);
        }
      }
    }
    return occ;
  }
}

// ---------------------------------------------------------------- playout clock
// Poses are shown `delay` seconds behind the newest one so that there is always a pair to interpolate;
// when the stream runs ahead of the wall clock (a game played as fast as possible, a stall), skip forward.
export class PlayoutClock {
  constructor(delay = 0.1, maxLag = 1.0) {
    this.delay = delay;
    this.maxLag = maxLag;
    this.offset = null;
  }

  // Called for each arriving pose time t (seconds since the game's first frame) at wall time now.
  arrived(t, now) {
    if (this.offset === null || t - this.time(now) > this.maxLag || this.time(now) - t > this.maxLag) {
      this.offset = now - (t - this.delay);
    }
  }

  time(now) { return this.offset === null ? 0 : now - this.offset; }
}
