// The one clock of a playback: the speech through Web Audio, and the time the listener hears now, which the page
// gives every character's mixer on each frame (stage.js). Web Audio, because its clock is continuous
// (HTMLMediaElement.currentTime moves in coarse steps), it stops while the context is suspended (so motion
// freezes with the sound) and an AudioBufferSourceNode cannot seek. A page with several stimuli (the slider
// page) gives every slot its own clock on one shared AudioContext; a stimulus shown without sound runs on a
// silent buffer of its length, so that it keeps the same clock, pause and end. No dependencies.

/** The browser would not start the sound: an autoplay block, or a context that did not start in time. */
export class AudioBlockedError extends Error {
  constructor(message) {
    super(message);
    this.name = 'AudioBlockedError';
  }
}

const RESUME_TIMEOUT_MS = 2000;
const STALE_STAMP_S = 0.1;
const TAIL_MAX_MS = 500; // past the end, the heard time is taken as the duration after this long at the latest

/**
 * Wait for `start()` (a context's resume, a video's play) to settle, at most RESUME_TIMEOUT_MS: an autoplay block
 * (NotAllowedError) or the time running out rejects with AudioBlockedError (`what` did not start); any other
 * failure as it is.
 */
export async function startedInTime(start, what) {
  let timer;
  const timeout = new Promise((_, reject) => {
    timer = setTimeout(() => reject(new AudioBlockedError(`${what} did not start`)), RESUME_TIMEOUT_MS);
  });
  try {
    await Promise.race([start(), timeout]);
  } catch (error) {
    if (error.name === 'NotAllowedError' || error instanceof AudioBlockedError) {
      throw new AudioBlockedError(error.message);
    }
    throw error;
  } finally {
    clearTimeout(timer);
  }
}

/** One AudioContext for a page's clocks (browsers limit how many a page may open). */
export function audioContext() {
  return new AudioContext({ latencyHint: 'interactive' });
}

/**
 * The speech of one playback and its heard time; `onended` is called when a playback's buffer has been
 * rendered. `context`: an AudioContext shared with the page's other clocks (one of its own by default).
 */
export class AudioClock {
  constructor({ context = null } = {}) {
    this.ctx = context ?? audioContext();
    this.buffer = null;
    this.source = null;
    this.startedAt = 0; // context time of sample 0 of the current playback (heard when outputTime() reaches it)
    this.lastTimeS = 0;
    this.state = 'idle'; // idle | playing | paused | ended | stopped
    this.endedAtMs = 0;
    this.onended = () => {};
  }

  /** Decode the speech (the bytes of its file, fetched by the page); resolves to its duration in seconds. */
  async load(bytes) {
    this.buffer = await this.ctx.decodeAudioData(bytes);
    return this.buffer.duration;
  }

  /** A silent buffer of `durationS` seconds: a stimulus shown without its speech keeps the clock and its end. */
  loadSilence(durationS) {
    if (!(durationS > 0)) throw new RangeError(`a silent clip needs a duration above 0 s, got ${durationS}`);
    const rate = this.ctx.sampleRate;
    this.buffer = this.ctx.createBuffer(1, Math.max(1, Math.round(durationS * rate)), rate);
    return this.buffer.duration;
  }

  get durationS() {
    return this.buffer ? this.buffer.duration : 0;
  }

  async ensureRunning() {
    if (this.ctx.state === 'running') return;
    await startedInTime(() => this.ctx.resume(), 'the audio context');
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

  /** End this playback where it is (another slot starts on the page): the next start is from the beginning. */
  stop() {
    if (this.source) {
      this.source.onended = null;
      this.source.stop();
      this.source = null;
    }
    if (this.state === 'playing' || this.state === 'paused') this.state = 'stopped';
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
