// The stage: one WebGL canvas with three viewports (left, centre, right), one scene, camera and AnimationMixer
// per character, drawn as cylinders along the bones. Takes parsed motions (bvh.js); the page sets every mixer to
// the audio clock's time (clock.js) and asks for a frame. Depends on three.js alone.
import * as THREE from 'three';

import { MotionError } from './bvh.js';

/** The characters' places on the stage, in viewport order; the page's rating groups carry the same names. */
export const POSITIONS = ['left', 'centre', 'right'];

const STAGE_STYLE = {
  background: 0xe4e4e2,
  gutter: 0xf7f7f5,
  figure: 0x46627f,
  grid: 0xbdbdb9,
  fovDeg: 30,
  margin: 1.12, // room around the motion's bounding box
  boneRadiusPerHeight: 0.012,
  headRadiusPerHeight: 0.05,
  gutterCssPx: 6,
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
  size: new THREE.Vector2(),
};

/** One character: its bones, mixer and the instanced meshes that draw it as capsule-like bones. */
export class Character {
  constructor(motion) {
    this.motion = motion;
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(STAGE_STYLE.background);
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8a86, 2.2));
    const key = new THREE.DirectionalLight(0xffffff, 1.6);
    key.position.set(0.4, 1.0, 0.8);
    this.scene.add(key);
    this.root = motion.root;
    this.scene.add(this.root);
    this.mixer = new THREE.AnimationMixer(this.root);
    this.action = this.mixer.clipAction(motion.clip);
    this.action.setLoop(THREE.LoopOnce, 1);
    this.action.clampWhenFinished = true;
    this.action.play();
    // Segments parent -> child for every bone whose parent is a bone too.
    this.segments = motion.bones.filter((bone) => bone.parent?.isBone).map((bone) => [bone.parent, bone]);
    this.camera = new THREE.PerspectiveCamera(STAGE_STYLE.fovDeg, 0.75, 0.01, 1e5);
  }

  /** Pose every bone at audio time t (seconds); the action is un-paused first because LoopOnce pauses at its end. */
  setTime(timeS) {
    this.action.paused = false;
    this.action.enabled = true;
    this.mixer.setTime(timeS);
    this.root.updateMatrixWorld(true);
  }

  /** Bounding box of all joints over the whole clip, sampled at up to 90 poses. */
  measure() {
    const box = new THREE.Box3();
    const point = new THREE.Vector3();
    const nSamples = Math.min(this.motion.nFrames, 90);
    for (let s = 0; s < nSamples; s += 1) {
      this.setTime(nSamples === 1 ? 0 : (s / (nSamples - 1)) * this.motion.durationS);
      for (const bone of this.motion.bones) box.expandByPoint(point.setFromMatrixPosition(bone.matrixWorld));
    }
    this.setTime(0);
    return box;
  }

  /** Build the meshes once the common figure size (height in BVH units) is known. */
  build(box, heightUnits) {
    const radius = heightUnits * STAGE_STYLE.boneRadiusPerHeight;
    const material = new THREE.MeshStandardMaterial({ color: STAGE_STYLE.figure, roughness: 0.55, metalness: 0.05 });
    this.sticks = new THREE.InstancedMesh(new THREE.CylinderGeometry(1, 1, 1, 12), material, this.segments.length);
    this.joints = new THREE.InstancedMesh(new THREE.SphereGeometry(1, 16, 12), material, this.motion.bones.length);
    this.sticks.frustumCulled = false;
    this.joints.frustumCulled = false;
    // A stick figure reads as a person once it has a head: a sphere on the head bone, if the skeleton names one.
    const head = this.motion.bones.find((bone) => /head/i.test(bone.name) && bone.parent?.isBone);
    if (head !== undefined) {
      const tip = head.children.find((child) => child.isBone) ?? null;
      // Big enough to cover the head bone itself, so its end joint does not poke out.
      const tipLength = tip === null ? 0 : tip.position.length();
      const headRadius = Math.max(heightUnits * STAGE_STYLE.headRadiusPerHeight, tipLength * 0.6);
      this.head = { bone: head, tip };
      this.headMesh = new THREE.Mesh(new THREE.SphereGeometry(headRadius, 24, 16), material);
      this.scene.add(this.headMesh);
    }
    this.radius = radius;
    this.scene.add(this.sticks, this.joints);
    const size = box.getSize(new THREE.Vector3());
    const grid = new THREE.GridHelper(heightUnits * 4, 16, STAGE_STYLE.grid, STAGE_STYLE.grid);
    const centre = box.getCenter(new THREE.Vector3());
    grid.position.set(centre.x, box.min.y, centre.z);
    this.scene.add(grid);
    this.centre = centre;
    this.floorY = box.min.y;
    this.depthUnits = size.z;
  }

  /** Aim this character's camera so a figure `heightUnits` tall and `widthUnits` wide fills the viewport. */
  frame(aspect, heightUnits, widthUnits) {
    const tanHalf = Math.tan(THREE.MathUtils.degToRad(STAGE_STYLE.fovDeg / 2));
    const needH = heightUnits * STAGE_STYLE.margin;
    const needW = widthUnits * STAGE_STYLE.margin;
    const distance = Math.max(needH / 2 / tanHalf, needW / 2 / (tanHalf * aspect)) + this.depthUnits / 2;
    const target = new THREE.Vector3(this.centre.x, this.floorY + heightUnits / 2, this.centre.z);
    this.camera.aspect = aspect;
    this.camera.position.set(target.x, target.y + heightUnits * 0.08, target.z + distance);
    this.camera.near = distance / 100;
    this.camera.far = distance * 100;
    this.camera.lookAt(target);
    this.camera.updateProjectionMatrix();
  }

  /** Copy the current pose (world matrices already updated by setTime) into the instance matrices. */
  updateMeshes() {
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
    s.setScalar(this.radius * 1.45);
    this.motion.bones.forEach((bone, k) => {
      m.compose(a.setFromMatrixPosition(bone.matrixWorld), q, s);
      this.joints.setMatrixAt(k, m);
    });
    this.sticks.instanceMatrix.needsUpdate = true;
    this.joints.instanceMatrix.needsUpdate = true;
    if (this.headMesh !== undefined) {
      // Centred between the head joint and its end (or on the joint when the file gives no head end).
      a.setFromMatrixPosition(this.head.bone.matrixWorld);
      if (this.head.tip !== null) a.add(b.setFromMatrixPosition(this.head.tip.matrixWorld)).multiplyScalar(0.5);
      this.headMesh.position.copy(a);
    }
  }
}

/** The one WebGL canvas holding three viewports (left, centre, right). */
export class Stage {
  constructor(canvas, motions) {
    this.canvas = canvas;
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true });
    this.renderer.setScissorTest(true);
    this.characters = motions.map((motion) => new Character(motion));
    const boxes = this.characters.map((character) => character.measure());
    const sizes = boxes.map((box) => box.getSize(new THREE.Vector3()));
    // A common scale for all three, so that no figure looks bigger or smaller than the others.
    this.heightUnits = Math.max(...sizes.map((size) => size.y));
    this.widthUnits = Math.max(...sizes.map((size) => Math.max(size.x, size.z)));
    if (!(this.heightUnits > 0)) throw new MotionError('the motions have no height: every joint sits at one point');
    this.characters.forEach((character, k) => character.build(boxes[k], this.heightUnits));
    this.resize();
  }

  resize() {
    const cssW = this.canvas.clientWidth;
    const cssH = this.canvas.clientHeight;
    if (cssW === 0 || cssH === 0) return;
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.renderer.setSize(cssW, cssH, false);
    const gutter = STAGE_STYLE.gutterCssPx;
    this.viewportW = (cssW - 2 * gutter) / 3;
    this.viewportH = cssH;
    for (const character of this.characters) character.frame(this.viewportW / cssH, this.heightUnits, this.widthUnits);
  }

  setTime(timeS) {
    for (const character of this.characters) character.setTime(timeS);
  }

  render() {
    const gutter = STAGE_STYLE.gutterCssPx;
    const full = this.renderer.getSize(SCRATCH.size);
    this.renderer.setScissor(0, 0, full.x, full.y);
    this.renderer.setClearColor(STAGE_STYLE.gutter);
    this.renderer.clear();
    this.characters.forEach((character, k) => {
      const x = k * (this.viewportW + gutter);
      character.updateMeshes();
      this.renderer.setViewport(x, 0, this.viewportW, this.viewportH);
      this.renderer.setScissor(x, 0, this.viewportW, this.viewportH);
      this.renderer.render(character.scene, character.camera);
    });
  }

  get mixerTimes() {
    return this.characters.map((character) => character.mixer.time);
  }
}
