// BVH text -> three.js skeleton + clip for one character: a strict check of the file (BVHLoader only logs
// problems) and the two fixes BVHLoader needs for our files (position channels, reserved joint names).
// Used by the page (static/js/trial.js), which hands each motion to stage.js, and by the browser test.
import * as THREE from 'three';
import { BVHLoader } from 'three/addons/loaders/BVHLoader.js';

const CHANNEL_NAMES = new Set(['Xposition', 'Yposition', 'Zposition', 'Xrotation', 'Yrotation', 'Zrotation']);
const POSITION_CHANNELS = new Set(['Xposition', 'Yposition', 'Zposition']);

/** A BVH text the player cannot show faithfully; the message names the source, the line and the numbers. */
export class MotionError extends Error {
  constructor(message) {
    super(message);
    this.name = 'MotionError';
  }
}

/**
 * Check a BVH text strictly and list its joints with their channels, in file (pre-)order.
 * BVHLoader only logs problems and goes on, so a short or ragged file would animate garbage; we refuse it instead.
 * Returns {joints: [{name, channels, line}], nFrames, frameTimeS, nChannels}.
 */
export function scanBvh(text, source) {
  const lines = text.split(/\r\n|\r|\n/);
  let i = 0;
  const next = () => {
    while (i < lines.length && lines[i].trim() === '') i += 1;
    if (i >= lines.length) throw new MotionError(`${source}: the file ends inside the header (line ${i})`);
    i += 1;
    return lines[i - 1].trim();
  };
  if (next() !== 'HIERARCHY') throw new MotionError(`${source}:${i}: expected HIERARCHY`);
  const joints = [];
  const seen = new Map();
  let depth = 0;
  let endSiteDepth = -1;
  let sawRoot = false;
  for (;;) {
    const line = next();
    const tokens = line.split(/\s+/);
    const keyword = tokens[0].toUpperCase();
    if (keyword === 'MOTION') break;
    if (keyword === 'ROOT' || keyword === 'JOINT') {
      if (keyword === 'ROOT' && sawRoot) throw new MotionError(`${source}:${i}: a second ROOT (one skeleton per file)`);
      sawRoot = true;
      const name = tokens[1] ?? '';
      if (seen.has(name)) {
        throw new MotionError(`${source}:${i}: joint name "${name}" repeats the one on line ${seen.get(name)}`);
      }
      seen.set(name, i);
      joints.push({ name, channels: [], line: i });
    } else if (keyword === 'END') {
      endSiteDepth = depth;
    } else if (keyword === '{') {
      depth += 1;
    } else if (keyword === '}') {
      depth -= 1;
      if (depth === endSiteDepth) endSiteDepth = -1;
    } else if (keyword === 'CHANNELS') {
      const declared = Number.parseInt(tokens[1], 10);
      const names = tokens.slice(2);
      if (endSiteDepth >= 0 || joints.length === 0) throw new MotionError(`${source}:${i}: CHANNELS outside a joint`);
      if (names.length !== declared) {
        throw new MotionError(`${source}:${i}: CHANNELS declares ${tokens[1]} channels and names ${names.length}`);
      }
      const unknown = names.find((name) => !CHANNEL_NAMES.has(name));
      if (unknown !== undefined) throw new MotionError(`${source}:${i}: unknown channel "${unknown}"`);
      joints[joints.length - 1].channels = names;
    } else if (keyword !== 'OFFSET') {
      throw new MotionError(`${source}:${i}: unexpected "${tokens[0]}" in the hierarchy`);
    }
  }
  if (joints.length === 0) throw new MotionError(`${source}: the hierarchy has no joints`);
  const framesMatch = /^Frames:\s*(\d+)$/.exec(next());
  if (framesMatch === null) throw new MotionError(`${source}:${i}: expected "Frames: N"`);
  const nFrames = Number.parseInt(framesMatch[1], 10);
  const timeMatch = /^Frame Time:\s*(\S+)$/.exec(next());
  const frameTimeS = timeMatch === null ? Number.NaN : Number(timeMatch[1]);
  if (!(frameTimeS > 0)) throw new MotionError(`${source}:${i}: expected "Frame Time: seconds" above 0`);
  const nChannels = joints.reduce((sum, joint) => sum + joint.channels.length, 0);
  let nRows = 0;
  for (; i < lines.length; i += 1) {
    const row = lines[i].trim();
    if (row === '') continue;
    nRows += 1;
    const values = row.split(/\s+/);
    if (values.length !== nChannels) {
      throw new MotionError(
        `${source}:${i + 1}: frame ${nRows - 1} has ${values.length} values, the header declares ${nChannels} channels`,
      );
    }
    if (!values.every((value) => Number.isFinite(Number(value)))) {
      throw new MotionError(`${source}:${i + 1}: frame ${nRows - 1} holds a value that is not a number`);
    }
  }
  if (nRows !== nFrames) {
    throw new MotionError(`${source}: the header declares ${nFrames} frames and ${nRows} frame rows follow`);
  }
  if (nFrames < 1) throw new MotionError(`${source}: the file has no frames`);
  return { joints, nFrames, frameTimeS, nChannels };
}

/**
 * Parse a BVH text into {root, bones, clip, nFrames, fps, durationS} for one character.
 *
 * BVHLoader composes each joint's rotation channels in the joint's own order (intrinsic, as BVH means them), so
 * per-joint rotation orders are right as loaded. Two things are fixed afterwards:
 * - position channels REPLACE a joint's offset in BVH (exporters that write 6 channels on every joint just repeat
 *   the offset), but BVHLoader adds them to it, which doubles every such bone: we subtract the offset back (on the
 *   root too, whose offset is usually zero; Holden's bvh.py reads root positions the same way);
 * - joint names with characters that three.js uses in track paths (`mixamorig:Hips`) would silently bind no bone:
 *   bones and tracks are renamed with PropertyBinding.sanitizeNodeName.
 */
export function parseMotion(text, source) {
  const scan = scanBvh(text, source);
  const { skeleton, clip } = new BVHLoader().parse(text);
  const bones = skeleton.bones;
  const rootBone = bones[0];
  const byName = new Map(bones.filter((bone) => bone.name !== 'ENDSITE').map((bone) => [bone.name, bone]));
  const renamed = new Map();
  const used = new Set();
  for (const joint of scan.joints) {
    let name = THREE.PropertyBinding.sanitizeNodeName(joint.name) || 'joint';
    for (let k = 1; used.has(name); k += 1) name = `${THREE.PropertyBinding.sanitizeNodeName(joint.name)}_${k}`;
    used.add(name);
    renamed.set(joint.name, name);
  }
  // Per joint with position channels, which of x, y, z they set (a joint may have only some of them).
  const positionAxes = new Map(
    scan.joints
      .filter((joint) => joint.channels.some((channel) => POSITION_CHANNELS.has(channel)))
      .map((joint) => [joint.name, ['X', 'Y', 'Z'].map((axis) => joint.channels.includes(`${axis}position`))]),
  );
  const tracks = [];
  for (const track of clip.tracks) {
    const dot = track.name.lastIndexOf('.');
    const jointName = track.name.slice(0, dot);
    const property = track.name.slice(dot + 1);
    const bone = byName.get(jointName);
    if (property === 'position') {
      // Joints without position channels get a constant track equal to their offset: drop it, the rest pose holds it.
      const axes = positionAxes.get(jointName);
      if (axes === undefined) continue;
      const offset = bone.position.toArray();
      const values = track.values; // (nFrames * 3,) offset + channel value, or the offset alone where no channel
      for (let k = 0; k < values.length; k += 3) {
        for (let axis = 0; axis < 3; axis += 1) if (axes[axis]) values[k + axis] -= offset[axis];
      }
    }
    track.name = `${renamed.get(jointName)}.${property}`;
    tracks.push(track);
  }
  for (const bone of bones) {
    if (bone.name === 'ENDSITE') bone.name = '';
    else bone.name = renamed.get(bone.name);
  }
  const durationS = (scan.nFrames - 1) * scan.frameTimeS;
  const fixedClip = new THREE.AnimationClip('motion', durationS, tracks);
  return { root: rootBone, bones, clip: fixedClip, nFrames: scan.nFrames, fps: 1 / scan.frameTimeS, durationS };
}
