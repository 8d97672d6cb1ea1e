// A video stimulus (MP4 or WebM with its own audio track) in a <video> element, with the clock interface of
// clock.js's AudioClock (load, start, pause, resume, stop, now, state, durationS, onended), so that a page logs
// the same playback events for a video as for a motion and its speech. A video heard with its own sound is
// synced to nothing but that: the browser plays both from one file. `VideosOnClock` holds muted videos to the
// clock of a speech played beside them (a pairwise page's two videos of the same speech). Imports only
// clock.js's AudioBlockedError and its start within a time limit.
import { AudioBlockedError, startedInTime } from './clock.js';

// A video held to another clock runs up to a quarter faster or slower to catch it up (2x the lag, per second),
// and is put straight onto its time when it is further off than a frame or so can be caught up smoothly.
const RATE_PER_S = 2;
const MAX_RATE_CHANGE = 0.25;
const SEEK_BEYOND_S = 0.25;

/** Resolves when `event` fires on `element`, rejects on its `error` event (naming `source`). */
function once(element, event, source) {
  return new Promise((resolve, reject) => {
    const done = () => {
      element.removeEventListener('error', failed);
      resolve();
    };
    const failed = () => {
      element.removeEventListener(event, done);
      const code = element.error ? ` (MediaError ${element.error.code}: ${element.error.message || 'no message'})` : '';
      reject(new Error(`${source}: the browser cannot play this video${code}`));
    };
    element.addEventListener(event, done, { once: true });
    element.addEventListener('error', failed, { once: true });
  });
}

/** One <video> stimulus; `element` is the page's own (it sits where the participant looks). */
export class VideoClip {
  constructor(element, { muted = false } = {}) {
    this.video = element;
    this.video.muted = muted;
    this.video.playsInline = true;
    this.video.preload = 'auto';
    this.video.controls = false; // no seek bar: a stimulus is played from its start to its end
    this.state = 'idle'; // idle | playing | paused | ended | stopped
    this.lastTimeS = 0;
    this.onended = () => {};
    this.video.addEventListener('ended', () => {
      if (this.state !== 'playing') return;
      this.state = 'ended';
      this.lastTimeS = this.durationS;
      this.onended();
    });
  }

  /** Take the file (an object URL of its fetched bytes); resolves to its duration once the first frame is in. */
  async load(url, source) {
    this.video.src = url;
    this.video.load();
    if (this.video.readyState < HTMLMediaElement.HAVE_CURRENT_DATA) await once(this.video, 'loadeddata', source);
    if (!(this.video.duration > 0) || !Number.isFinite(this.video.duration)) {
      throw new Error(`${source}: the video reports no duration (got ${this.video.duration})`);
    }
    return this.video.duration;
  }

  get durationS() {
    return Number.isFinite(this.video.duration) ? this.video.duration : 0;
  }

  async play() {
    try {
      await startedInTime(() => this.video.play(), 'the video');
    } catch (error) {
      if (error instanceof AudioBlockedError) this.video.pause(); // blocked: not left to start later
      throw error;
    }
  }

  /** From the beginning (first play or replay); rejects with AudioBlockedError under an autoplay block. */
  async start() {
    this.video.pause();
    this.video.currentTime = 0;
    this.lastTimeS = 0;
    this.state = 'playing';
    try {
      await this.play();
    } catch (error) {
      this.state = 'idle';
      throw error;
    }
  }

  async pause() {
    if (this.state !== 'playing') return;
    this.state = 'paused';
    this.video.pause();
  }

  async resume() {
    if (this.state !== 'paused') return;
    this.state = 'playing';
    try {
      await this.play();
    } catch (error) {
      this.state = 'paused';
      throw error;
    }
  }

  stop() {
    if (this.state === 'playing' || this.state === 'paused') {
      this.video.pause();
      this.state = 'stopped';
    }
  }

  /** Seconds into the video now; never backwards within one playback, the duration after its end. */
  now() {
    if (this.state === 'playing') {
      this.lastTimeS = Math.max(this.lastTimeS, Math.min(this.video.currentTime, this.durationS));
    }
    return this.lastTimeS;
  }

  get moving() {
    return this.state === 'playing';
  }
}

/**
 * Muted videos held to another clock (clock.js's AudioClock of a speech they share: a pairwise page's two
 * videos, or a video slot with a clip of its own), with that clock's interface. `follow()`, on every frame,
 * nudges each video's rate toward the clock's time and seeks one that is far off.
 */
export class VideosOnClock {
  constructor(clock, clips) {
    if (clips.length === 0) throw new RangeError('videos on a clock need at least one video');
    this.clock = clock;
    this.clips = clips;
    for (const clip of clips) clip.video.muted = true;
    this.onended = () => {};
    clock.onended = () => {
      for (const clip of this.clips) clip.stop();
      this.onended();
    };
  }

  get state() {
    return this.clock.state;
  }

  get durationS() {
    return this.clock.durationS;
  }

  get moving() {
    return this.clock.moving;
  }

  get videos() {
    return this.clips.map((clip) => clip.video);
  }

  async start() {
    await this.clock.start();
    // Muted, so no autoplay policy stands in the way; a video that cannot start is put right by follow().
    await Promise.all(this.clips.map((clip) => clip.start().catch(() => {})));
  }

  async pause() {
    await this.clock.pause();
    await Promise.all(this.clips.map((clip) => clip.pause()));
  }

  async resume() {
    await this.clock.resume();
    await Promise.all(this.clips.map((clip) => clip.resume().catch(() => {})));
  }

  stop() {
    this.clock.stop();
    for (const clip of this.clips) clip.stop();
  }

  now() {
    return this.clock.now();
  }

  follow() {
    if (this.clock.state !== 'playing') return;
    const target = this.clock.now();
    for (const { video } of this.clips) {
      const ahead = video.currentTime - target;
      if (Math.abs(ahead) > SEEK_BEYOND_S) {
        video.currentTime = Math.min(target, video.duration);
        video.playbackRate = 1;
      } else {
        video.playbackRate = 1 - Math.max(-MAX_RATE_CHANGE, Math.min(MAX_RATE_CHANGE, ahead * RATE_PER_S));
      }
    }
  }
}
