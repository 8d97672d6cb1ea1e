// The stage: one WebGL canvas (browsers cap a page's WebGL contexts at 8-16) with one scene, camera and
// AnimationMixer per character, drawn side by side in a viewport each (the side-by-side and pairwise pages) or
// one at a time over the whole canvas (the slider page, whose K figures share one view); how a character is drawn
// is humanoid.js's (or figure.js's sticks). Takes parsed motions (bvh.js); the page sets the mixers to their
// clock's time (clock.js) and asks for a frame. Depends on three.js alone.
import * as THREE from 'three';

import { MotionError } from './bvh.js';
import { StickFigure } from './figure.js';
import { HumanoidFigure } from './humanoid.js';

/** The paper's three places on the stage, in viewport order; a page's config may name 2-4 of its own. */
export const POSITIONS = ['left', 'centre', 'right'];
/** How a character can be drawn (the page config's `figure`): a humanoid body, or the ball-and-stick view. */
export const FIGURES = ['humanoid', 'sticks'];
/** A page config's `figure` ("humanoid" when absent), checked: a MotionError names any other. */
export function configFigure(config) {
  const figure = config.figure ?? FIGURES[0];
  if (!FIGURES.includes(figure)) {
    throw new MotionError(`#trial-config figure "${figure}": the player draws ${FIGURES.join(' or ')}`);
  }
  return figure;
}

/** How the characters share the canvas: a viewport each, side by side, or one at a time over all of it. */
export const LAYOUTS = ['row', 'single'];

const STAGE_STYLE = {
  background: 0xe4e4e2,
  gutter: 0xf7f7f5,
  grid: 0xbdbdb9,
  fovDeg: 30,
  margin: 1.12, // room around the motion's bounding box
  gutterCssPx: 6, // the page's --stage-gutter (static/css/trial.css): the rating columns sit under the viewports
};

const SCRATCH_SIZE = new THREE.Vector2();

/** One character: its scene, camera and mixer, and the figure that draws its skeleton (humanoid.js, figure.js). */
export class Character {
  constructor(motion, { figure = FIGURES[0] } = {}) {
    if (!FIGURES.includes(figure)) throw new RangeError(`figure "${figure}": the player draws ${FIGURES.join(' or ')}`);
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
    this.camera = new THREE.PerspectiveCamera(STAGE_STYLE.fovDeg, 0.75, 0.01, 1e5);
    // The humanoid is shaped from the skeleton in its first pose; the sticks wait for the common height (build).
    this.figure = null;
    if (figure === 'humanoid') {
      this.setTime(0);
      this.figure = new HumanoidFigure(motion);
    }
  }

  /** Pose every bone at audio time t (seconds); the action is un-paused first because LoopOnce pauses at its end. */
  setTime(timeS) {
    this.action.paused = false;
    this.action.enabled = true;
    this.mixer.setTime(timeS);
    this.root.updateMatrixWorld(true);
  }

  /** Bounding box of all joints (and of the body, for the humanoid) over the whole clip, at up to 90 poses. */
  measure() {
    const box = new THREE.Box3();
    const point = new THREE.Vector3();
    const nSamples = Math.min(this.motion.nFrames, 90);
    for (let s = 0; s < nSamples; s += 1) {
      this.setTime(nSamples === 1 ? 0 : (s / (nSamples - 1)) * this.motion.durationS);
      for (const bone of this.motion.bones) box.expandByPoint(point.setFromMatrixPosition(bone.matrixWorld));
      if (this.figure !== null) {
        this.figure.update();
        this.figure.expandBox(box);
      }
    }
    this.setTime(0);
    return box;
  }

  /** Build the figure and the floor once the common figure size (height in BVH units) is known. */
  build(box, heightUnits) {
    if (this.figure === null) this.figure = new StickFigure(this.motion, heightUnits);
    this.scene.add(this.figure.object);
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
}

/**
 * The one WebGL canvas: a viewport per motion side by side (`layout: 'row'`, three on the paper's trial), or
 * `layout: 'single'`, the character `show(k)` chose over the whole canvas (none until then).
 */
export class Stage {
  constructor(canvas, motions, { figure = FIGURES[0], layout = LAYOUTS[0] } = {}) {
    if (!LAYOUTS.includes(layout)) {
      throw new RangeError(`layout "${layout}": the stage lays out ${LAYOUTS.join(' or ')}`);
    }
    if (motions.length === 0) throw new MotionError('the stage has no motion to show');
    this.canvas = canvas;
    this.layout = layout;
    this.shown = null; // the character drawn in the single layout
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true });
    this.renderer.setScissorTest(true);
    this.characters = motions.map((motion) => new Character(motion, { figure }));
    const boxes = this.characters.map((character) => character.measure());
    const sizes = boxes.map((box) => box.getSize(new THREE.Vector3()));
    // A common scale for all, so that no figure looks bigger or smaller than the others.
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
    const n = this.layout === 'row' ? this.characters.length : 1;
    this.viewportW = (cssW - (n - 1) * gutter) / n;
    this.viewportH = cssH;
    for (const character of this.characters) character.frame(this.viewportW / cssH, this.heightUnits, this.widthUnits);
  }

  /** Every character at time t (seconds); `setTime(t, k)` only character k (slots that play on their own). */
  setTime(timeS, k = null) {
    if (k !== null) this.characters[k].setTime(timeS);
    else for (const character of this.characters) character.setTime(timeS);
  }

  /** The single layout's character from the next frame on (null: the empty stage). */
  show(k) {
    if (this.layout !== 'single') throw new Error('show() is for the single layout; the row shows every character');
    if (k !== null && !(Number.isInteger(k) && k >= 0 && k < this.characters.length)) {
      throw new RangeError(`character ${k}: the stage has ${this.characters.length}`);
    }
    this.shown = k;
  }

  render() {
    const gutter = STAGE_STYLE.gutterCssPx;
    const full = this.renderer.getSize(SCRATCH_SIZE);
    this.renderer.setScissor(0, 0, full.x, full.y);
    this.renderer.setClearColor(this.layout === 'row' ? STAGE_STYLE.gutter : STAGE_STYLE.background);
    this.renderer.clear();
    const drawn = this.layout === 'row' ? this.characters : this.shown === null ? [] : [this.characters[this.shown]];
    drawn.forEach((character, k) => {
      const x = k * (this.viewportW + gutter);
      character.figure.update();
      this.renderer.setViewport(x, 0, this.viewportW, this.viewportH);
      this.renderer.setScissor(x, 0, this.viewportW, this.viewportH);
      this.renderer.render(character.scene, character.camera);
    });
  }

  get mixerTimes() {
    return this.characters.map((character) => character.mixer.time);
  }
}
