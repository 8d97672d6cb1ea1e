// The humanoid figure's torso (humanoid.js): one smooth surface from the crotch to the base of the neck, lofted
// through rounded cross-sections between the hip and shoulder joints of the first pose and skinned to the spine
// bones (each ring follows the spine bones around it, blended across every spine joint), so it bends and twists
// with the spine without creases. Built once per figure; the renderer poses it on the GPU (three's skinning).
import * as THREE from 'three';

const RING_POINTS = 28;
const SECTIONS = 22;
const SQUARENESS = 2.6; // superellipse exponent of the cross-sections: 2 is an ellipse, higher is boxier
// The torso's outline from the hip line (s = 0) to the shoulder line (s = 1): half width and half depth per unit
// of standing height H; 'hips' and 'shoulders' are the half distance of those joints plus `pad`.
const PROFILE = [
  { s: -0.16, across: ['hips', 0.012, 0.62], deep: 0.045 },
  { s: -0.05, across: ['hips', 0.054], deep: 0.068 },
  { s: 0.12, across: ['hips', 0.05], deep: 0.068 },
  { s: 0.4, across: ['waist'], deep: 0.06 },
  { s: 0.66, across: ['chest'], deep: 0.069 },
  { s: 0.87, across: ['shoulders', 0.006], deep: 0.065 },
  { s: 1.0, across: ['shoulders', -0.006], deep: 0.056 },
  { s: 1.07, across: ['shoulders', 0, 0.55], deep: 0.046 },
  { s: 1.12, across: [null, 0.042], deep: 0.034 },
];

function catmullRom(points, s, key) {
  let i = 0;
  while (i < points.length - 2 && s > points[i + 1].s) i += 1;
  const p0 = points[Math.max(i - 1, 0)];
  const p1 = points[i];
  const p2 = points[i + 1];
  const p3 = points[Math.min(i + 2, points.length - 1)];
  const t = Math.min(1, Math.max(0, (s - p1.s) / (p2.s - p1.s)));
  const m1 = ((p2[key] - p0[key]) / (p2.s - p0.s || 1)) * (p2.s - p1.s);
  const m2 = ((p3[key] - p1[key]) / (p3.s - p1.s || 1)) * (p2.s - p1.s);
  const t2 = t * t;
  const t3 = t2 * t;
  return (2 * t3 - 3 * t2 + 1) * p1[key] + (t3 - 2 * t2 + t) * m1 + (-2 * t3 + 3 * t2) * p2[key] + (t3 - t2) * m2;
}

/**
 * The torso of one figure. `frame`: {hipMid, up, left, forward, length} of the first pose (world space), `half`:
 * {hips, shoulders} half distances of those joints, `spine`: the joints from the pelvis up to the chest, `at`:
 * a bone's world position in the first pose, `H`: the standing height. Returns {mesh, bounds}: the skinned mesh
 * and, for measuring, spheres {bone, local, radius} that hold it.
 */
export function buildTorso({ frame, half, spine, at, H, material }) {
  const { hipMid, up, left, forward, length } = frame;
  const widths = {
    hips: half.hips,
    shoulders: half.shoulders,
    waist: 0.88 * Math.min(half.hips + 0.05 * H, half.shoulders + 0.01 * H),
    chest: 0.5 * (0.88 * Math.min(half.hips + 0.05 * H, half.shoulders) + half.shoulders) + 0.012 * H,
  };
  const profile = PROFILE.map(({ s, across: [base, pad = 0, scale = 1], deep }) => ({
    s,
    across: ((base === null ? 0 : widths[base]) + pad * H) * scale,
    deep: deep * H,
  }));
  // Each spine joint's height along the torso axis, made strictly increasing: joints at one place (a zero
  // offset, CMU's Hips and LowerBack) then share the region around it half and half, as any joint does.
  const joints = spine.map((joint) => ({ joint, h: at(joint).sub(hipMid).dot(up) }));
  for (let k = 1; k < joints.length; k += 1) joints[k].h = Math.max(joints[k].h, joints[k - 1].h + 1e-6 * H);
  const skinBones = joints.map((j) => j.joint);
  // Weights of a point at height h: full on the bone of the segment it is in, shared half and half at a joint.
  const weightsAt = (h) => {
    const n = joints.length;
    if (n === 1) return [[0, 1]];
    let k = 0;
    while (k < n - 1 && h >= joints[k + 1].h) k += 1;
    if (k === n - 1) {
      const t = Math.min(0.5, (h - joints[k].h) / (0.04 * H));
      return [[k, 0.5 + t], [k - 1, 0.5 - t]];
    }
    const t = (h - joints[k].h) / (joints[k + 1].h - joints[k].h);
    if (k === 0 && t < 0.5) return [[0, 1]];
    if (t < 0.5) return [[k, 0.5 + t], [k - 1, 0.5 - t]];
    return [[k, 1.5 - t], [k + 1, t - 0.5]];
  };
  const sMin = profile[0].s;
  const sMax = profile.at(-1).s;
  const positions = [];
  const skinIndex = [];
  const skinWeight = [];
  const bounds = [];
  const centre = new THREE.Vector3();
  const point = new THREE.Vector3();
  const push = (p, h) => {
    positions.push(p.x, p.y, p.z);
    const w = weightsAt(h);
    skinIndex.push(w[0][0], w[1]?.[0] ?? 0, 0, 0);
    skinWeight.push(w[0][1], w[1]?.[1] ?? 0, 0, 0);
  };
  for (let k = 0; k < SECTIONS; k += 1) {
    const s = sMin + ((sMax - sMin) * k) / (SECTIONS - 1);
    const across = catmullRom(profile, s, 'across');
    const deep = catmullRom(profile, s, 'deep');
    centre.copy(hipMid).addScaledVector(up, s * length);
    const h = s * length;
    for (let i = 0; i < RING_POINTS; i += 1) {
      const angle = (2 * Math.PI * i) / RING_POINTS;
      const c = Math.cos(angle);
      const d = Math.sin(angle);
      // A superellipse: |x/a|^n + |z/b|^n = 1.
      const x = Math.sign(c) * Math.abs(c) ** (2 / SQUARENESS) * across;
      const z = Math.sign(d) * Math.abs(d) ** (2 / SQUARENESS) * deep;
      point.copy(centre).addScaledVector(left, x).addScaledVector(forward, z);
      push(point, h);
    }
    const main = skinBones[weightsAt(h)[0][0]];
    bounds.push({ bone: main, centre: centre.clone(), radius: Math.max(across, deep) });
  }
  // Caps: one point below the lowest ring and one above the highest.
  const bottom = hipMid.clone().addScaledVector(up, (sMin - 0.02) * length);
  const top = hipMid.clone().addScaledVector(up, (sMax + 0.015) * length);
  push(bottom, (sMin - 0.02) * length);
  push(top, (sMax + 0.015) * length);
  const index = [];
  for (let k = 0; k + 1 < SECTIONS; k += 1) {
    for (let i = 0; i < RING_POINTS; i += 1) {
      const a = k * RING_POINTS + i;
      const b = k * RING_POINTS + ((i + 1) % RING_POINTS);
      const c = a + RING_POINTS;
      const d = b + RING_POINTS;
      index.push(a, d, b, a, c, d); // counter-clockwise seen from outside
    }
  }
  const bottomIndex = SECTIONS * RING_POINTS;
  const topIndex = bottomIndex + 1;
  const last = (SECTIONS - 1) * RING_POINTS;
  for (let i = 0; i < RING_POINTS; i += 1) {
    const j = (i + 1) % RING_POINTS;
    index.push(bottomIndex, i, j);
    index.push(topIndex, last + j, last + i);
  }
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.Float32BufferAttribute(positions, 3));
  geometry.setAttribute('skinIndex', new THREE.Uint16BufferAttribute(skinIndex, 4));
  geometry.setAttribute('skinWeight', new THREE.Float32BufferAttribute(skinWeight, 4));
  geometry.setIndex(index);
  geometry.computeVertexNormals();
  const mesh = new THREE.SkinnedMesh(geometry, material);
  mesh.frustumCulled = false; // posed on the GPU, away from its bind-pose bounds
  // Bound in the first pose: the bones' inverse world matrices now are the bind matrices.
  mesh.bind(new THREE.Skeleton(skinBones), new THREE.Matrix4());
  const local = bounds.map(({ bone, centre: c, radius }) => ({
    bone,
    local: c.clone().applyMatrix4(bone.matrixWorld.clone().invert()),
    radius,
  }));
  return { mesh, bounds: local };
}
