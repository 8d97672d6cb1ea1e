// The two instanced primitives of the humanoid figure (humanoid.js), each one draw call per figure: tapered
// capsules between two points (limbs, neck, palm, fingers, feet), placed by the vertex shader from their end
// points and radii, and ellipsoids (the head) placed by a matrix. Geometry and materials
// are made once per page and shared by every figure; setting a pose writes into preallocated arrays only.
import * as THREE from 'three';

const CAPSULE_DETAIL = { capSegments: 6, radialSegments: 16 };
const ELLIPSOID_DETAIL = { widthSegments: 28, heightSegments: 18 };

let sharedCapsule = null;
let sharedSphere = null;
const materials = new Map(); // 'capsule:#rrggbb' / 'ellipsoid:#rrggbb' -> material

// A unit capsule (radius 1, straight part 1 long, centred): its vertices with y > 0 belong to the end cap
// (centre y = 0.5), the others to the start cap (y = -0.5); the shader moves each cap to its end point and radius.
function unitCapsule() {
  if (sharedCapsule === null) {
    const { capSegments, radialSegments } = CAPSULE_DETAIL;
    sharedCapsule = new THREE.CapsuleGeometry(1, 1, capSegments, radialSegments, 1);
  }
  return sharedCapsule;
}

function unitSphere() {
  if (sharedSphere === null) {
    sharedSphere = new THREE.SphereGeometry(1, ELLIPSOID_DETAIL.widthSegments, ELLIPSOID_DETAIL.heightSegments);
  }
  return sharedSphere;
}

const CAPSULE_ATTRIBUTES = /* glsl */ `
attribute vec3 capsuleStart;
attribute vec3 capsuleEnd;
attribute vec2 capsuleRadius;
`;

// Replaces three's <beginnormal_vertex>: the cap's unit offset in a frame whose y runs along the capsule is the
// surface normal; the frame's twist about the axis does not matter, a capsule is round.
const CAPSULE_NORMAL = /* glsl */ `
vec3 capsuleAxis = capsuleEnd - capsuleStart;
float capsuleLength = length(capsuleAxis);
vec3 capsuleY = capsuleLength > 1e-12 ? capsuleAxis / capsuleLength : vec3(0.0, 1.0, 0.0);
vec3 capsuleHelper = abs(capsuleY.y) < 0.9 ? vec3(0.0, 1.0, 0.0) : vec3(1.0, 0.0, 0.0);
vec3 capsuleX = normalize(cross(capsuleHelper, capsuleY));
vec3 capsuleZ = cross(capsuleX, capsuleY);
bool capsuleAtEnd = position.y > 0.0;
vec3 capsuleUnit = vec3(position.x, position.y - (capsuleAtEnd ? 0.5 : -0.5), position.z);
vec3 objectNormal = capsuleUnit.x * capsuleX + capsuleUnit.y * capsuleY + capsuleUnit.z * capsuleZ;
`;

// Replaces three's <begin_vertex>: each cap around its own end point, at its own radius.
const CAPSULE_POSITION = /* glsl */ `
vec3 transformed = capsuleAtEnd
  ? capsuleEnd + capsuleRadius.y * objectNormal
  : capsuleStart + capsuleRadius.x * objectNormal;
`;

function surfaceMaterial(color) {
  return new THREE.MeshStandardMaterial({ color, roughness: 0.62, metalness: 0.0 });
}

/** The capsules' material: three's standard (lit) material with the capsule placement in its vertex shader. */
export function capsuleMaterial(color) {
  const key = `capsule:${new THREE.Color(color).getHexString()}`;
  if (!materials.has(key)) {
    const material = surfaceMaterial(color);
    material.onBeforeCompile = (shader) => {
      shader.vertexShader = CAPSULE_ATTRIBUTES + shader.vertexShader
        .replace('#include <beginnormal_vertex>', CAPSULE_NORMAL)
        .replace('#include <begin_vertex>', CAPSULE_POSITION);
    };
    material.customProgramCacheKey = () => 'gesturelab-capsule-1';
    materials.set(key, material);
  }
  return materials.get(key);
}

/** The ellipsoids' material: the same surface as the capsules', without the shader change. */
export function ellipsoidMaterial(color) {
  const key = `ellipsoid:${new THREE.Color(color).getHexString()}`;
  if (!materials.has(key)) materials.set(key, surfaceMaterial(color));
  return materials.get(key);
}

/** `count` tapered capsules in one draw call; radii are fixed at construction, end points set per pose. */
export class CapsuleBatch {
  constructor(radii, material) {
    const count = radii.length / 2;
    const base = unitCapsule();
    const geometry = new THREE.InstancedBufferGeometry();
    geometry.index = base.index;
    geometry.setAttribute('position', base.getAttribute('position'));
    geometry.setAttribute('normal', base.getAttribute('normal'));
    this.start = new THREE.InstancedBufferAttribute(new Float32Array(count * 3), 3);
    this.end = new THREE.InstancedBufferAttribute(new Float32Array(count * 3), 3);
    this.start.setUsage(THREE.DynamicDrawUsage);
    this.end.setUsage(THREE.DynamicDrawUsage);
    geometry.setAttribute('capsuleStart', this.start);
    geometry.setAttribute('capsuleEnd', this.end);
    geometry.setAttribute('capsuleRadius', new THREE.InstancedBufferAttribute(Float32Array.from(radii), 2));
    geometry.instanceCount = count;
    this.radii = Float32Array.from(radii); // (count * 2,) start radius, end radius
    this.count = count;
    this.mesh = new THREE.Mesh(geometry, material);
    this.mesh.frustumCulled = false; // the geometry's own bounds say nothing about where the shader puts it
  }

  /** Capsule k from (ax, ay, az) to (bx, by, bz). */
  set(k, ax, ay, az, bx, by, bz) {
    const s = this.start.array;
    const e = this.end.array;
    s[3 * k] = ax;
    s[3 * k + 1] = ay;
    s[3 * k + 2] = az;
    e[3 * k] = bx;
    e[3 * k + 1] = by;
    e[3 * k + 2] = bz;
  }

  commit() {
    this.start.needsUpdate = true;
    this.end.needsUpdate = true;
  }

  /** Grow `box` to hold every capsule as last set. */
  expandBox(box) {
    const s = this.start.array;
    const e = this.end.array;
    for (let k = 0; k < this.count; k += 1) {
      expandBySphere(box, s[3 * k], s[3 * k + 1], s[3 * k + 2], this.radii[2 * k]);
      expandBySphere(box, e[3 * k], e[3 * k + 1], e[3 * k + 2], this.radii[2 * k + 1]);
    }
  }
}

/** `count` ellipsoids in one draw call: a unit sphere placed, turned and scaled by each instance's matrix. */
export class EllipsoidBatch {
  constructor(count, material) {
    this.mesh = new THREE.InstancedMesh(unitSphere(), material, count);
    this.mesh.instanceMatrix.setUsage(THREE.DynamicDrawUsage);
    this.mesh.frustumCulled = false;
    this.count = count;
  }

  set(k, matrix) {
    this.mesh.setMatrixAt(k, matrix);
  }

  commit() {
    this.mesh.instanceMatrix.needsUpdate = true;
  }

  /** Grow `box` to hold every ellipsoid as last set (each as the sphere of its longest axis). */
  expandBox(box) {
    const m = this.mesh.instanceMatrix.array;
    for (let k = 0; k < this.count; k += 1) {
      const o = 16 * k;
      const radius = Math.sqrt(
        Math.max(
          m[o] ** 2 + m[o + 1] ** 2 + m[o + 2] ** 2,
          m[o + 4] ** 2 + m[o + 5] ** 2 + m[o + 6] ** 2,
          m[o + 8] ** 2 + m[o + 9] ** 2 + m[o + 10] ** 2,
        ),
      );
      expandBySphere(box, m[o + 12], m[o + 13], m[o + 14], radius);
    }
  }
}

function expandBySphere(box, x, y, z, r) {
  box.min.x = Math.min(box.min.x, x - r);
  box.min.y = Math.min(box.min.y, y - r);
  box.min.z = Math.min(box.min.z, z - r);
  box.max.x = Math.max(box.max.x, x + r);
  box.max.y = Math.max(box.max.y, y + r);
  box.max.z = Math.max(box.max.z, z + r);
}
