// The study's trial player: loads one trial's three BVH motions and its speech, draws the three characters in one
// WebGL canvas with every AnimationMixer driven by the audio clock, then unlocks, validates and submits the ratings.
// Loaded as an ES module by templates/trial.html; talks to the study backend only through #trial-config and its URLs.
import * as THREE from 'three';
import { BVHLoader } from 'three/addons/loaders/BVHLoader.js';

export const POSITIONS = ['left', 'centre', 'right'];

const CHANNEL_NAMES = new Set(['Xposition', 'Yposition', 'Zposition', 'Xrotation', 'Yrotation', 'Zrotation']);
const POSITION_CHANNELS = new Set(['Xposition', 'Yposition', 'Zposition']);

/** A BVH text the player cannot show faithfully; the message names the source, the line and the numbers. */
export class MotionError extends Error {
  constructor(message) {
    super(message);
    this.name = 'MotionError';
  }
}

// ---------------------------------------------------------------------------------------------------------------
// Motion: BVH text -> three.js skeleton + clip, with the two fixes BVHLoader needs for our files.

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

// ---------------------------------------------------------------------------------------------------------------
// Stage: one renderer, three viewports (scissor), one scene and camera per character.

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

// ---------------------------------------------------------------------------------------------------------------
// Audio clock: Web Audio, because its clock is continuous (HTMLMediaElement.currentTime moves in coarse steps), it
// stops while the context is suspended (so motion freezes with the sound) and an AudioBufferSourceNode cannot seek.

export class AudioBlockedError extends Error {
  constructor(message) {
    super(message);
    this.name = 'AudioBlockedError';
  }
}

const RESUME_TIMEOUT_MS = 2000;
const STALE_STAMP_S = 0.1;
const TAIL_MAX_MS = 500; // past the end, the heard time is taken as the duration after this long at the latest

export class AudioClock {
  constructor() {
    this.ctx = new AudioContext({ latencyHint: 'interactive' });
    this.buffer = null;
    this.source = null;
    this.startedAt = 0; // context time of sample 0 of the current playback (heard when outputTime() reaches it)
    this.lastTimeS = 0;
    this.state = 'idle'; // idle | playing | paused | ended
    this.endedAtMs = 0;
    this.onended = () => {};
  }

  async load(url) {
    const response = await fetch(url, { credentials: 'same-origin' });
    if (!response.ok) throw new Error(`audio: HTTP ${response.status}`);
    this.buffer = await this.ctx.decodeAudioData(await response.arrayBuffer());
    return this.buffer.duration;
  }

  get durationS() {
    return this.buffer ? this.buffer.duration : 0;
  }

  async ensureRunning() {
    if (this.ctx.state === 'running') return;
    let timer;
    const timeout = new Promise((_, reject) => {
      timer = setTimeout(() => reject(new AudioBlockedError('the audio context did not start')), RESUME_TIMEOUT_MS);
    });
    try {
      await Promise.race([this.ctx.resume(), timeout]);
    } catch (error) {
      if (error.name === 'NotAllowedError' || error instanceof AudioBlockedError) {
        throw new AudioBlockedError(error.message);
      }
      throw error;
    } finally {
      clearTimeout(timer);
    }
    if (this.ctx.state !== 'running') throw new AudioBlockedError(`the audio context is ${this.ctx.state}`);
  }

  /** Start from the beginning (first play or replay); rejects with AudioBlockedError under an autoplay block. */
  async start() {
    await this.ensureRunning();
    if (this.source) {
      this.source.onended = null;
      this.source.stop();
    }
    const source = this.ctx.createBufferSource();
    source.buffer = this.buffer;
    source.connect(this.ctx.destination);
    // A short lead keeps the start sample-exact even if this task is late; the clock reads 0 until then.
    this.startedAt = this.ctx.currentTime + 0.05;
    source.start(this.startedAt);
    source.onended = () => {
      if (this.source !== source) return;
      // The buffer has been rendered; its last samples reach the speakers one output latency later.
      this.state = 'ended';
      this.endedAtMs = performance.now();
      this.onended();
    };
    this.source = source;
    this.lastTimeS = 0;
    this.state = 'playing';
  }

  async pause() {
    if (this.state !== 'playing') return;
    this.state = 'paused';
    await this.ctx.suspend();
  }

  async resume() {
    if (this.state !== 'paused') return;
    await this.ensureRunning();
    this.state = 'playing';
  }

  /**
   * Context time of the sample leaving the speakers now. currentTime is the next sample to be rendered; it leads
   * what is heard by the base and output latencies. The output timestamp (the last audio callback's context and
   * performance.now() times) refines that between callbacks, but extrapolating it across a stalled audio thread
   * would run ahead of the sound, so it never goes past the latency-corrected currentTime.
   */
  outputTime() {
    const rendered = this.ctx.currentTime - (this.ctx.baseLatency || 0) - (this.ctx.outputLatency || 0);
    const stamp = this.ctx.getOutputTimestamp ? this.ctx.getOutputTimestamp() : null;
    if (stamp && stamp.performanceTime > 0 && stamp.contextTime > 0) {
      const sinceS = (performance.now() - stamp.performanceTime) / 1000;
      if (sinceS >= 0 && sinceS < STALE_STAMP_S) return Math.min(stamp.contextTime + sinceS, rendered);
    }
    return rendered;
  }

  /** Seconds into the speech the listener hears now: 0 before the first play, the duration after the end. */
  now() {
    if (this.moving) {
      const t = Math.min(Math.max(this.outputTime() - this.startedAt, 0), this.durationS);
      this.lastTimeS = Math.max(this.lastTimeS, t); // monotonic within one playback despite jitter in the stamps
      if (this.state === 'ended' && performance.now() - this.endedAtMs > TAIL_MAX_MS) this.lastTimeS = this.durationS;
    }
    return this.lastTimeS;
  }

  /** Whether the heard time is advancing: while playing, and after the end until the last sample is heard. */
  get moving() {
    return this.state === 'playing' || (this.state === 'ended' && this.lastTimeS < this.durationS);
  }
}

// ---------------------------------------------------------------------------------------------------------------
// Event log: batched, fire-and-forget with retry; sendBeacon when the page goes away.

const EVENT_FLUSH_MS = 2000;
const EVENT_BATCH = 8;
const EVENTS_PER_REQUEST = 50; // the server takes at most 200 per request

class EventLog {
  constructor(url, csrfToken) {
    this.url = url;
    this.csrfToken = csrfToken;
    this.queue = [];
    this.inFlight = false;
    this.retryMs = 1000;
    this.timer = null;
  }

  log(type, audioTimeS) {
    this.queue.push({ type, t_client_ms: Math.round(performance.now() * 10) / 10, audio_time_s: audioTimeS });
    if (this.queue.length >= EVENT_BATCH) this.flush();
    else if (this.timer === null) this.timer = setTimeout(() => this.flush(), EVENT_FLUSH_MS);
  }

  async flush() {
    clearTimeout(this.timer);
    this.timer = null;
    if (this.inFlight || this.queue.length === 0) return;
    const batch = this.queue.splice(0, EVENTS_PER_REQUEST);
    this.inFlight = true;
    try {
      const response = await fetch(this.url, {
        method: 'POST',
        credentials: 'same-origin',
        keepalive: true,
        headers: { 'Content-Type': 'application/json', 'X-CSRFToken': this.csrfToken },
        body: JSON.stringify({ events: batch }),
      });
      // A 4xx will not get better by resending; only network errors and 5xx are retried.
      if (response.status >= 500) throw new Error(`events: HTTP ${response.status}`);
      this.retryMs = 1000;
      if (this.queue.length > 0) this.timer = setTimeout(() => this.flush(), 0);
    } catch {
      this.queue.unshift(...batch);
      this.timer = setTimeout(() => this.flush(), this.retryMs);
      this.retryMs = Math.min(this.retryMs * 2, 30000);
    } finally {
      this.inFlight = false;
    }
  }

  beacon() {
    while (this.queue.length > 0) {
      const events = this.queue.splice(0, EVENTS_PER_REQUEST);
      const body = JSON.stringify({ events, csrf_token: this.csrfToken });
      navigator.sendBeacon(this.url, new Blob([body], { type: 'application/json' }));
    }
  }
}

// ---------------------------------------------------------------------------------------------------------------
// Ratings: native radio groups, locked until the first complete playback.

class RatingForm {
  constructor(root) {
    this.fieldsets = [...root.querySelectorAll('fieldset.rating')];
    for (const fieldset of this.fieldsets) {
      fieldset.addEventListener('change', () => fieldset.classList.remove('unanswered'));
    }
  }

  setDisabled(disabled) {
    for (const fieldset of this.fieldsets) {
      for (const input of fieldset.querySelectorAll('input[type="radio"]')) input.disabled = disabled;
    }
  }

  unlock() {
    this.setDisabled(false);
  }

  firstUnanswered() {
    return this.fieldsets.find((fieldset) => fieldset.querySelector('input:checked') === null) ?? null;
  }

  markUnanswered() {
    for (const fieldset of this.fieldsets) {
      fieldset.classList.toggle('unanswered', fieldset.querySelector('input:checked') === null);
    }
  }

  /** {left: {Q1: 5, ...}, centre: {...}, right: {...}} from the checked radios. */
  answers() {
    const answers = {};
    for (const fieldset of this.fieldsets) {
      const { position, question } = fieldset.dataset;
      const checked = fieldset.querySelector('input:checked');
      answers[position] ??= {};
      answers[position][question] = Number.parseInt(checked.value, 10);
    }
    return answers;
  }
}

// ---------------------------------------------------------------------------------------------------------------
// The page.

const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));
const SUBMIT_RETRY_MS = [1000, 2000, 4000, 8000, 16000];

async function fetchText(url, source) {
  const response = await fetch(url, { credentials: 'same-origin' });
  if (!response.ok) throw new Error(`${source}: HTTP ${response.status}`);
  return response.text();
}

function prefetch(next) {
  if (!next) return;
  for (const url of [next.audio_url, ...next.motion_urls]) {
    // Reading the body puts the file in the HTTP cache (the server sends max-age); a failure here only costs the
    // next page a normal load, so it is not reported.
    fetch(url, { credentials: 'same-origin', priority: 'low' })
      .then((response) => response.arrayBuffer())
      .catch(() => {});
  }
}

async function errorMessage(response) {
  try {
    const body = await response.json();
    if (typeof body.error === 'string') return body.error;
  } catch {
    // not JSON: fall through to the status line
  }
  return `HTTP ${response.status}`;
}

function runTrial(config) {
  const text = config.text;
  const canvas = document.getElementById('stage');
  const playButton = document.getElementById('play');
  const submitButton = document.getElementById('submit');
  const status = document.getElementById('status');
  const playLabel = playButton.textContent;
  const form = new RatingForm(document);
  const events = new EventLog(config.events_url, config.csrf_token);
  const clock = new AudioClock();
  const say = (message) => {
    status.textContent = message;
  };

  let stage = null;
  let frames = 0;
  let dirty = true;
  let playedOnce = false;
  let firstEndMs = null;
  let saving = false;
  // For the browser test, no condition information: clockReadMs is the performance.now() at which audioTime
  // was read, so that the test can set it against the audio context's own clock.
  const state = {
    loaded: false,
    audioTime: 0,
    durationS: 0,
    mixerTimes: [0, 0, 0],
    ended: false,
    frames: 0,
    clockReadMs: 0,
  };
  Object.defineProperty(window, 'trialState', {
    get: () => Object.freeze({ ...state, mixerTimes: [...state.mixerTimes] }),
    configurable: false,
  });

  // Busy controls stay focusable (aria-disabled) so keyboard focus is not thrown to the page body mid-trial.
  const setPlayBusy = (busy, label) => {
    playButton.setAttribute('aria-disabled', String(busy));
    if (label !== undefined) playButton.textContent = label;
  };
  playButton.disabled = true;
  submitButton.disabled = true;
  form.setDisabled(true);

  const tick = () => {
    if (stage !== null && (clock.moving || dirty)) {
      const clockReadMs = performance.now();
      const t = clock.now();
      stage.setTime(t);
      stage.render();
      frames += 1;
      dirty = false;
      Object.assign(state, { audioTime: t, mixerTimes: stage.mixerTimes, frames, clockReadMs });
    }
    requestAnimationFrame(tick);
  };

  clock.onended = () => {
    events.log('ended', clock.durationS);
    state.ended = true;
    dirty = true;
    setPlayBusy(false, text.play_again);
    if (!playedOnce) {
      playedOnce = true;
      firstEndMs = performance.now();
      form.unlock();
      submitButton.disabled = false;
    }
    if (!saving) say('');
  };

  playButton.addEventListener('click', async () => {
    if (playButton.getAttribute('aria-disabled') === 'true' || stage === null) return;
    const replay = clock.state === 'ended';
    const resume = clock.state === 'paused';
    setPlayBusy(true);
    try {
      if (resume) await clock.resume();
      else await clock.start();
    } catch (error) {
      if (!(error instanceof AudioBlockedError)) throw error;
      say(text.audio_blocked);
      setPlayBusy(false);
      return;
    }
    events.log(replay ? 'replay' : 'play', clock.now());
    state.ended = false;
    setPlayBusy(true, text.playing);
    say(playedOnce ? text.playing : text.listen_to_end);
  });

  document.addEventListener('visibilitychange', async () => {
    const hidden = document.visibilityState === 'hidden';
    events.log(hidden ? 'visibility_hidden' : 'visibility_visible', clock.now());
    // Speech without the motion is no trial: hold both while the page is hidden; the participant resumes it.
    if (hidden && clock.state === 'playing') {
      await clock.pause();
      events.log('pause', clock.now());
      dirty = true; // draw the pose of the very moment the sound stopped
      setPlayBusy(false, playLabel);
      if (!saving) say('');
    }
    if (hidden) events.beacon();
  });
  window.addEventListener('pagehide', () => events.beacon());

  new ResizeObserver(() => {
    if (stage === null) return;
    stage.resize();
    dirty = true;
  }).observe(canvas);

  document.addEventListener('change', (event) => {
    // The request to answer everything has done its job once nothing is left unanswered.
    if (event.target.closest('fieldset.rating') && status.textContent === text.answer_all && !form.firstUnanswered()) {
      say('');
    }
  });

  submitButton.addEventListener('click', async () => {
    if (saving || !playedOnce) return;
    const missing = form.firstUnanswered();
    if (missing !== null) {
      form.markUnanswered();
      say(text.answer_all);
      missing.querySelector('input').focus();
      return;
    }
    saving = true;
    const body = JSON.stringify({
      answers: form.answers(),
      response_time_ms: Math.round(performance.now() - firstEndMs),
    });
    // The answers stay on screen but cannot change while they are being saved.
    form.setDisabled(true);
    submitButton.setAttribute('aria-disabled', 'true');
    say(text.saving);
    events.flush();
    for (let attempt = 0; ; attempt += 1) {
      let response = null;
      try {
        response = await fetch(config.submit_url, {
          method: 'POST',
          credentials: 'same-origin',
          headers: { 'Content-Type': 'application/json', 'X-CSRFToken': config.csrf_token },
          body,
        });
      } catch {
        response = null; // network error: retried below
      }
      if (response !== null && response.ok) {
        // A reply cut short is retried like a lost one: the server answers a repeat with already_saved.
        const reply = await response.json().catch(() => null);
        if (reply !== null && typeof reply.next_url === 'string') {
          events.beacon();
          window.location.assign(reply.next_url);
          return;
        }
        response = null;
      }
      if (response !== null && response.status < 500) {
        say(await errorMessage(response));
        form.setDisabled(false);
        submitButton.setAttribute('aria-disabled', 'false');
        saving = false;
        return;
      }
      say(text.save_failed_retrying);
      await sleep(SUBMIT_RETRY_MS[Math.min(attempt, SUBMIT_RETRY_MS.length - 1)]);
    }
  });

  const load = async () => {
    if (config.motion_urls.length !== POSITIONS.length) {
      const n = config.motion_urls.length;
      throw new MotionError(`the trial lists ${n} motions, the stage shows ${POSITIONS.length}`);
    }
    const sources = POSITIONS.map((position) => `${position} motion`);
    const [motions] = await Promise.all([
      Promise.all(
        config.motion_urls.map(async (url, k) => parseMotion(await fetchText(url, sources[k]), sources[k])),
      ),
      clock.load(config.audio_url),
    ]);
    stage = new Stage(canvas, motions);
    state.loaded = true;
    state.durationS = clock.durationS;
    dirty = true;
    playButton.disabled = false;
    setPlayBusy(false);
    prefetch(config.prefetch);
  };
  requestAnimationFrame(tick);
  load().catch((error) => {
    events.log('load_error', 0);
    events.flush();
    say(`${text.load_failed} (${error.message})`);
    throw error;
  });
}

const configElement = document.getElementById('trial-config');
if (configElement !== null) runTrial(JSON.parse(configElement.textContent));
