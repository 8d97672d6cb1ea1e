// The humanoid character the participants see: a faceless mannequin built from one BVH skeleton (stage.js's
// Character makes one per motion). Limbs, neck, palms, fingers and feet are tapered capsules between joints
// (shapes.js), the torso one surface skinned to the spine (torso.js), the head an ellipsoid on the head bone.
// Joint roles come from rig.js; every size is a fraction of a standing height estimated from the bone lengths,
// so the same body fits any rig and unit.
import * as THREE from 'three';

import { findRoles, SIDES } from './rig.js';
import { CapsuleBatch, capsuleMaterial, EllipsoidBatch, ellipsoidMaterial } from './shapes.js';
import { buildTorso } from './torso.js';

const FIGURE_COLOUR = 0x46627f; // figure.js's stick figure's, on the stage's light grey

// Radii at the start and end of each part, per unit of standing height H (adult proportions, rounded).
const RADII = {
  pelvis: [0.05, 0.05], // pelvis to hip joints, where no torso could be shaped
  inner: [0.024, 0.024], // chest to the clavicles' roots: inside the torso
  clavicle: [0.02, 0.027],
  upperArm: [0.03, 0.024],
  forearm: [0.025, 0.018],
  palm: [0.0125, 0.0105],
  finger: [0.0058, 0.0042],
  mitten: [0.016, 0.012],
  thigh: [0.05, 0.034],
  shin: [0.036, 0.022],
  foot: [0.023, 0.02],
  toes: [0.02, 0.016],
  neck: [0.031, 0.028],
  generic: [0.018, 0.018],
  trunk: [0.07, 0.07], // the spine, where no torso could be shaped (no shoulders or hips found)
};
// Each limb part runs from one role to the next (the radius tapers over that length).
const LIMBS = {
  clavicle: 'shoulder',
  upperArm: 'elbow',
  forearm: 'wrist',
  thigh: 'knee',
  shin: 'ankle',
  foot: 'toe',
};
const ROLE_PART = {
  clavicle: 'clavicle',
  shoulder: 'upperArm',
  elbow: 'forearm',
  wrist: 'hand',
  hip: 'thigh',
  knee: 'shin',
  ankle: 'foot',
  toe: 'toes',
};
// Limb lengths per unit of height (Drillis and Contini's segment table): thigh, shank, upper arm, forearm.
const LENGTH_PER_HEIGHT = { thigh: 0.245, shin: 0.246, upperArm: 0.186, forearm: 0.146, pelvisToHead: 0.34 };
const HAND = { palmFraction: 0.6, mittenLength: 0.095 };
const HEAD = { width: 0.1, depth: 0.12, height: 0.125, minHeight: 0.11, maxHeight: 0.13, chin: 0.03, ahead: 0.01 };

const boneChildren = (bone) => bone.children.filter((child) => child.isBone);

function isAncestor(ancestor, bone) {
  for (let b = bone.parent; b?.isBone; b = b.parent) if (b === ancestor) return true;
  return false;
}

function pathLength(from, to) {
  let length = 0;
  for (let b = to; b !== from && b?.isBone; b = b.parent) length += b.position.length();
  return length;
}

function leaves(bone) {
  const children = boneChildren(bone);
  return children.length === 0 ? [bone] : children.flatMap(leaves);
}

function median(values) {
  const sorted = [...values].sort((a, b) => a - b);
  const mid = sorted.length >> 1;
  return sorted.length % 2 === 1 ? sorted[mid] : (sorted[mid - 1] + sorted[mid]) / 2;
}

/** Standing height in file units, from the limb lengths (the median of what each limb says), else the spine. */
export function estimateHeight(roles, bones) {
  const says = [];
  for (const side of SIDES) {
    const r = roles[side];
    for (const [part, a, b] of [
      ['thigh', r.hip, r.knee],
      ['shin', r.knee, r.ankle],
      ['upperArm', r.shoulder, r.elbow],
      ['forearm', r.elbow, r.wrist],
    ]) {
      if (a !== null && b !== null && pathLength(a, b) > 0) says.push(pathLength(a, b) / LENGTH_PER_HEIGHT[part]);
    }
  }
  if (says.length > 0) return median(says);
  if (roles.pelvis !== null && roles.head !== null && pathLength(roles.pelvis, roles.head) > 0) {
    return pathLength(roles.pelvis, roles.head) / LENGTH_PER_HEIGHT.pelvisToHead;
  }
  // Nothing human to go by: twice the longest reach from the root, so the figure is at least drawn.
  const root = bones[0];
  return 2 * Math.max(1e-6, ...leaves(root).map((leaf) => pathLength(root, leaf)));
}

/** Label every joint with the body part its bone belongs to ('upperArm', 'hand', 'neck' ... or 'generic'). */
function labelJoints(bones, roles) {
  const own = new Map();
  if (roles.pelvis !== null) own.set(roles.pelvis, 'pelvis');
  for (const bone of roles.spine.slice(1)) own.set(bone, 'trunk');
  for (const bone of roles.neck) own.set(bone, 'neck');
  if (roles.chest !== null) own.set(roles.chest, 'chest');
  if (roles.head !== null) own.set(roles.head, 'head');
  for (const side of SIDES) {
    for (const [role, part] of Object.entries(ROLE_PART)) {
      const bone = roles[side][role];
      if (bone !== null) own.set(bone, part);
    }
  }
  const labels = new Map();
  for (const bone of bones) {
    const inherited = bone.parent?.isBone ? labels.get(bone.parent) : 'above';
    // Above the pelvis (Bandai-Namco's joint_Root on the floor) nothing is drawn.
    labels.set(bone, own.get(bone) ?? (bone === bones[0] && roles.pelvis !== bone ? 'above' : inherited));
  }
  return labels;
}

/**
 * The figure of one skeleton. Built in the first pose (the bones' world matrices must be up to date), which
 * also places the torso and head on their bones; `update()` follows the current pose, allocating nothing.
 */
export class HumanoidFigure {
  constructor(motion) {
    const bones = motion.bones;
    const at = (bone) => new THREE.Vector3().setFromMatrixPosition(bone.matrixWorld);
    this.roles = findRoles(bones, at);
    const roles = this.roles;
    const heightUnits = estimateHeight(roles, bones);
    this.heightUnits = heightUnits;
    const epsilon = heightUnits * 1e-4;
    const labels = labelJoints(bones, roles);
    this.ellipsoidBones = [];
    this.ellipsoidLocal = [];
    this.torso = null;
    const torso = this.buildTorso(at, heightUnits);
    const head = this.buildHead(at, heightUnits, torso);
    const radii = [];
    this.capStart = [];
    this.capEnd = [];
    this.capMinLength = []; // > 0 for a mitten: stretched to this length along its direction
    this.capBack = []; // for a mitten: the elbow, whose direction it takes when it has none of its own
    const add = (startBone, endBone, r0, r1, minLength = 0, back = null) => {
      this.capStart.push(startBone);
      this.capEnd.push(endBone);
      this.capMinLength.push(minLength);
      this.capBack.push(back);
      radii.push(r0 * heightUnits, r1 * heightUnits);
    };
    const limbLength = (start, part) => {
      const side = SIDES.find((s) => Object.values(roles[s]).includes(start));
      const endBone = side === undefined ? null : roles[side][LIMBS[part]];
      if (endBone !== null && endBone !== undefined && isAncestor(start, endBone)) return pathLength(start, endBone);
      return Math.max(epsilon, ...leaves(start).map((leaf) => pathLength(start, leaf)));
    };
    for (const child of bones) {
      const parent = child.parent;
      if (!parent?.isBone || child.position.length() <= epsilon) continue;
      let part = labels.get(parent);
      if (part === 'above' || part === 'hand' || (part === 'head' && head)) continue;
      if (part === 'pelvis') part = leadsTo(child, roles.spine) ? 'trunk' : 'pelvis';
      if (part === 'chest') part = roles.head !== null && leadsTo(child, [roles.head]) ? 'neck' : 'inner';
      // The torso covers the spine and the pelvis; where it could not be shaped, thick capsules stand in.
      if (torso && (part === 'trunk' || part === 'pelvis')) continue;
      if (part === 'head') part = 'neck';
      const [r0, r1] = RADII[part] ?? RADII.generic;
      if (part in LIMBS) {
        const start = limbStartOf(parent, labels, part);
        const length = limbLength(start, part);
        const t0 = Math.min(1, pathLength(start, parent) / length);
        const t1 = Math.min(1, pathLength(start, child) / length);
        add(parent, child, r0 + (r1 - r0) * t0, r0 + (r1 - r0) * t1);
      } else {
        add(parent, child, r0, r1);
      }
    }
    for (const side of SIDES) {
      const wrist = roles[side].wrist;
      if (wrist !== null) this.buildHand(wrist, roles[side].elbow, add, epsilon);
    }
    this.capsules = new CapsuleBatch(radii, capsuleMaterial(FIGURE_COLOUR));
    this.ellipsoids = new EllipsoidBatch(this.ellipsoidBones.length, ellipsoidMaterial(FIGURE_COLOUR));
    this.object = new THREE.Group();
    this.object.add(this.capsules.mesh, this.ellipsoids.mesh);
    if (this.torso !== null) this.object.add(this.torso.mesh);
    this.scratch = { a: new THREE.Vector3(), b: new THREE.Vector3(), c: new THREE.Vector3(), m: new THREE.Matrix4() };
    this.update();
  }

  /** Fingers (palm capsules to the knuckles, thin ones after), or one mitten when the hand has no fingers. */
  buildHand(wrist, elbow, add, epsilon) {
    const tips = leaves(wrist);
    const fingered = tips.some((tip) => {
      let segments = 0;
      for (let b = tip; b !== wrist; b = b.parent) if (b.position.length() > epsilon) segments += 1;
      return segments >= 3;
    });
    if (fingered) {
      // A bone is palm while it ends within the first 60% of the longest finger through it, finger after.
      const reachThrough = (bone) => Math.max(...leaves(bone).map((leaf) => pathLength(wrist, leaf)));
      const stack = [...boneChildren(wrist)];
      while (stack.length > 0) {
        const child = stack.pop();
        stack.push(...boneChildren(child));
        if (child.position.length() <= epsilon) continue;
        const total = reachThrough(child);
        const f0 = pathLength(wrist, child.parent) / total;
        const f1 = pathLength(wrist, child) / total;
        const radius = (f) => {
          const [p0, p1] = RADII.palm;
          const [q0, q1] = RADII.finger;
          if (f <= HAND.palmFraction) return p0 + ((p1 - p0) * f) / HAND.palmFraction;
          return q0 + ((q1 - q0) * (f - HAND.palmFraction)) / (1 - HAND.palmFraction);
        };
        const inPalm = f1 <= HAND.palmFraction + 1e-9;
        add(child.parent, child, inPalm ? radius(f0) : radius(Math.max(f0, HAND.palmFraction + 1e-6)), radius(f1));
      }
      return;
    }
    // One mitten toward the farthest point of the hand (not the thumb's when there is a choice).
    const far = (tip) => pathLength(wrist, tip) - (/thumb/i.test(tip.parent?.name ?? '') ? epsilon * 10 : 0);
    const tip = tips.reduce((a, b) => (far(b) > far(a) ? b : a));
    const [r0, r1] = RADII.mitten;
    add(wrist, tip, r0, r1, HAND.mittenLength * this.heightUnits, elbow);
  }

  /** The torso (torso.js), skinned to the spine; false when the shoulders or hips are not known. */
  buildTorso(at, H) {
    const r = this.roles;
    const sides = SIDES.map((side) => r[side]);
    if (r.pelvis === null || r.chest === null || sides.some((s) => s.shoulder === null || s.hip === null)) return false;
    const [left, right] = sides;
    const hipMid = at(left.hip).add(at(right.hip)).multiplyScalar(0.5);
    const shoulderMid = at(left.shoulder).add(at(right.shoulder)).multiplyScalar(0.5);
    const up = shoulderMid.clone().sub(hipMid);
    const length = up.length();
    if (!(length > 0)) return false;
    up.divideScalar(length);
    const across = at(left.shoulder).sub(at(right.shoulder)).add(at(left.hip).sub(at(right.hip)));
    across.addScaledVector(up, -across.dot(up));
    if (!(across.length() > 0)) return false;
    across.normalize();
    this.bodyAxes = { left: across, up, forward: new THREE.Vector3().crossVectors(across, up) };
    const half = {
      hips: at(left.hip).distanceTo(at(right.hip)) / 2,
      shoulders: at(left.shoulder).distanceTo(at(right.shoulder)) / 2,
    };
    const frame = { hipMid, length, ...this.bodyAxes };
    this.torso = buildTorso({ frame, half, spine: r.spine, at, H, material: ellipsoidMaterial(FIGURE_COLOUR) });
    return true;
  }

  /** The head: an ellipsoid from the chin to the crown, a little ahead of the neck, carried by the head bone. */
  buildHead(at, H, torso) {
    const r = this.roles;
    if (r.head === null) return false;
    const joint = at(r.head);
    const top = r.headTop === null ? null : at(r.headTop);
    const below = r.neck.at(-2) ?? r.chest ?? r.head.parent;
    const up = top !== null && top.distanceTo(joint) > 1e-9 * H ? top.clone().sub(joint) : joint.clone().sub(at(below));
    if (!(up.length() > 0)) up.set(0, 1, 0);
    up.normalize();
    let height = HEAD.height * H;
    let centre;
    if (top !== null) {
      height = Math.min(HEAD.maxHeight * H, Math.max(HEAD.minHeight * H, top.distanceTo(joint) + HEAD.chin * H));
      centre = top.clone().addScaledVector(up, -height / 2);
    } else {
      centre = joint.clone().addScaledVector(up, height / 2 - HEAD.chin * H);
    }
    const forward = torso ? this.bodyAxes.forward.clone() : new THREE.Vector3(0, 0, 1);
    forward.addScaledVector(up, -forward.dot(up));
    if (forward.lengthSq() < 1e-12) forward.set(1, 0, 0).addScaledVector(up, -up.x);
    forward.normalize();
    const left = new THREE.Vector3().crossVectors(up, forward);
    centre.addScaledVector(forward, HEAD.ahead * H);
    this.attach(r.head, centre, { left, up, forward }, [(HEAD.width * H) / 2, height / 2, (HEAD.depth * H) / 2]);
    return true;
  }

  /** An ellipsoid placed now (world axes and semi-axes), kept on `bone` as the bone moves. */
  attach(bone, centre, axes, semi) {
    const basis = new THREE.Matrix4().makeBasis(axes.left, axes.up, axes.forward);
    const world = new THREE.Matrix4().compose(
      centre,
      new THREE.Quaternion().setFromRotationMatrix(basis),
      new THREE.Vector3(...semi),
    );
    this.ellipsoidBones.push(bone);
    this.ellipsoidLocal.push(bone.matrixWorld.clone().invert().multiply(world));
  }

  /** Follow the current pose (the bones' world matrices, as the mixer left them). */
  update() {
    const { a, b, c, m } = this.scratch;
    for (let k = 0; k < this.capStart.length; k += 1) {
      a.setFromMatrixPosition(this.capStart[k].matrixWorld);
      b.setFromMatrixPosition(this.capEnd[k].matrixWorld);
      const minLength = this.capMinLength[k];
      if (minLength > 0) {
        b.sub(a);
        if (b.lengthSq() < minLength * minLength * 1e-6 && this.capBack[k] !== null) {
          b.copy(a).sub(c.setFromMatrixPosition(this.capBack[k].matrixWorld));
        }
        const length = b.length();
        if (length > 0) b.multiplyScalar(Math.max(length, minLength) / length);
        b.add(a);
      }
      this.capsules.set(k, a.x, a.y, a.z, b.x, b.y, b.z);
    }
    this.capsules.commit();
    for (let k = 0; k < this.ellipsoidBones.length; k += 1) {
      this.ellipsoids.set(k, m.multiplyMatrices(this.ellipsoidBones[k].matrixWorld, this.ellipsoidLocal[k]));
    }
    this.ellipsoids.commit();
  }

  /** Grow `box` to hold the body in the current pose. */
  expandBox(box) {
    this.capsules.expandBox(box);
    this.ellipsoids.expandBox(box);
    if (this.torso === null) return;
    const { a } = this.scratch;
    for (const { bone, local, radius } of this.torso.bounds) {
      a.copy(local).applyMatrix4(bone.matrixWorld);
      box.expandByPoint(a.addScalar(radius));
      box.expandByPoint(a.addScalar(-2 * radius));
    }
  }
}

/** Whether `bone` is, or leads down to, one of `targets`. */
function leadsTo(bone, targets) {
  return targets.some((target) => target === bone || isAncestor(bone, target));
}

/** The joint where the limb part of `bone` starts: the nearest ancestor-or-self labelled with another part. */
function limbStartOf(bone, labels, part) {
  let start = bone;
  while (start.parent?.isBone && labels.get(start.parent) === part) start = start.parent;
  return start;
}
