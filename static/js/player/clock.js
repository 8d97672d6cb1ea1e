// The one clock of a trial: the speech through Web Audio, and the time the listener hears now, which the page
// gives every character's mixer on each frame (stage.js). Web Audio, because its clock is continuous
// (HTMLMediaElement.currentTime moves in coarse steps), it stops while the context is suspended (so motion
// freezes with the sound) and an AudioBufferSourceNode cannot seek. No dependencies.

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

/** The speech of one trial and its heard time; `onended` is called when a playback's buffer has been rendered. */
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

  /** Decode the speech (the bytes of its file, fetched by the page); resolves to its duration in seconds. */
  async load(bytes) {
    this.buffer = await this.ctx.decodeAudioData(bytes);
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
