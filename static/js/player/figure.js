// How a character is drawn: a stick figure of cylinders along the bones and spheres at the joints (two
// InstancedMeshes), plus a head sphere when a bone is named like a head, in one colour. Its own module so that
// another figure (a humanoid) can replace it: stage.js only calls `new StickFigure(...)`, adds `.object` to the
// character's scene and calls `update()` after every pose. Depends on three.js alone.
import * as THREE from 'three';

const FIGURE_STYLE = {
  colour: 0x46627f,
  boneRadiusPerHeight: 0.012,
  headRadiusPerHeight: 0.05,
  jointRadiusPerBone: 1.45,
};

// Reused every frame for every bone, so drawing allocates nothing.
const SCRATCH = {
  a: new THREE.Vector3(),
  b: new THREE.Vector3(),
  up: new THREE.Vector3(0, 1, 0),
  dir: new THREE.Vector3(),
  q: new THREE.Quaternion(),
  s: new THREE.Vector3(),
  m: new THREE.Matrix4(),
};

/** The stick figure of one motion's skeleton (bones from bvh.js), sized for a figure `heightUnits` tall. */
export class StickFigure {
  constructor(motion, heightUnits) {
    this.bones = motion.bones;
    // Segments parent -> child for every bone whose parent is a bone too.
    this.segments = motion.bones.filter((bone) => bone.parent?.isBone).map((bone) => [bone.parent, bone]);
    this.radius = heightUnits * FIGURE_STYLE.boneRadiusPerHeight;
    const material = new THREE.MeshStandardMaterial({ color: FIGURE_STYLE.colour, roughness: 0.55, metalness: 0.05 });
    this.sticks = new THREE.InstancedMesh(new THREE.CylinderGeometry(1, 1, 1, 12), material, this.segments.length);
    this.joints = new THREE.InstancedMesh(new THREE.SphereGeometry(1, 16, 12), material, this.bones.length);
    this.sticks.frustumCulled = false;
    this.joints.frustumCulled = false;
    this.object = new THREE.Group();
    this.object.add(this.sticks, this.joints);
    // A stick figure reads as a person once it has a head: a sphere on the head bone, if the skeleton names one.
    const head = this.bones.find((bone) => /head/i.test(bone.name) && bone.parent?.isBone);
    this.head = null;
    if (head !== undefined) {
      const tip = head.children.find((child) => child.isBone) ?? null;
      // Big enough to cover the head bone itself, so its end joint does not poke out.
      const tipLength = tip === null ? 0 : tip.position.length();
      const headRadius = Math.max(heightUnits * FIGURE_STYLE.headRadiusPerHeight, tipLength * 0.6);
      this.head = { bone: head, tip, mesh: new THREE.Mesh(new THREE.SphereGeometry(headRadius, 24, 16), material) };
      this.object.add(this.head.mesh);
    }
  }

  /** Copy the current pose (world matrices already updated) into the instance matrices. */
  update() {
    const { a, b, up, dir, q, s, m } = SCRATCH;
    this.segments.forEach(([parent, child], k) => {
      a.setFromMatrixPosition(parent.matrixWorld);
      b.setFromMatrixPosition(child.matrixWorld);
      dir.subVectors(b, a);
      const length = dir.length();
      if (length > 0) q.setFromUnitVectors(up, dir.divideScalar(length));
      s.set(this.radius, length, this.radius);
      m.compose(a.add(b).multiplyScalar(0.5), q, s);
      this.sticks.setMatrixAt(k, m);
    });
    q.identity();
    s.setScalar(this.radius * FIGURE_STYLE.jointRadiusPerBone);
    this.bones.forEach((bone, k) => {
      m.compose(a.setFromMatrixPosition(bone.matrixWorld), q, s);
      this.joints.setMatrixAt(k, m);
    });
    this.sticks.instanceMatrix.needsUpdate = true;
    this.joints.instanceMatrix.needsUpdate = true;
    if (this.head !== null) {
      // Centred between the head joint and its end (or on the joint when the file gives no head end).
      a.setFromMatrixPosition(this.head.bone.matrixWorld);
      if (this.head.tip !== null) a.add(b.setFromMatrixPosition(this.head.tip.matrixWorld)).multiplyScalar(0.5);
      this.head.mesh.position.copy(a);
    }
  }
}
