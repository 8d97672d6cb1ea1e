// One play button and the clip it plays (clock.js's AudioClock, video.js's VideoClip or VideoGroup): start,
// replay and resume on a press, a pause when the page hides (speech without its motion is no trial) or when
// another slot of the page starts, and the playback events the server checks listening by (events.js), each
// tagged with the slot's fields. What the button and the status line say is the page's (`onState`). Imports
// only clock.js's AudioBlockedError.
import { AudioBlockedError } from './clock.js';

/**
 * States reported to `onState(state)`: 'ready' (loaded, never played), 'playing', 'paused' (held with the
 * page hidden), 'stopped' (another slot took over), 'ended', 'blocked' (the browser refused the sound).
 */
export class Playback {
  constructor({ button, clip, events, eventFields = {}, onState = () => {}, onEnded = () => {} }) {
    this.button = button;
    this.clip = clip;
    this.events = events;
    this.eventFields = eventFields;
    this.onState = onState;
    this.onEnded = onEnded;
    this.nEnded = 0; // playbacks that reached their end
    this.started = false;
    this.setBusy(true);
    clip.onended = () => {
      this.events.log('ended', this.clip.durationS, this.eventFields);
      this.nEnded += 1;
      this.setBusy(false);
      this.onState('ended');
      this.onEnded(this.nEnded);
    };
  }

  /** Busy controls stay focusable (aria-disabled), so keyboard focus is not thrown to the page body. */
  setBusy(busy) {
    this.button.setAttribute('aria-disabled', String(busy));
  }

  get busy() {
    return this.button.getAttribute('aria-disabled') === 'true';
  }

  /** The clip is loaded: the button can play it. */
  ready() {
    this.button.disabled = false;
    this.setBusy(false);
    this.onState('ready');
  }

  get playing() {
    return this.clip.state === 'playing';
  }

  /**
   * The button's press: resume after a pause, else start from the beginning (a `play` the first time, a
   * `replay` after an end or an interruption, which the server counts as a new run). Resolves to whether the
   * clip plays.
   */
  async press() {
    if (this.busy || this.button.disabled) return false;
    const resume = this.clip.state === 'paused';
    const replay = this.started && !resume;
    this.setBusy(true);
    try {
      if (resume) await this.clip.resume();
      else await this.clip.start();
    } catch (error) {
      if (!(error instanceof AudioBlockedError)) throw error;
      this.setBusy(false);
      this.onState('blocked');
      return false;
    }
    this.started = true;
    this.events.log(replay ? 'replay' : 'play', this.clip.now(), this.eventFields);
    this.onState('playing');
    return true;
  }

  /** The page was hidden: hold sound and motion where they are; the participant resumes with the button. */
  async hold() {
    if (!this.playing) return;
    await this.clip.pause();
    this.events.log('pause', this.clip.now(), this.eventFields);
    this.setBusy(false);
    this.onState('paused');
  }

  /** Another slot starts: this playback ends where it is (logged as a pause), the next press starts anew. */
  interrupt() {
    const state = this.clip.state;
    if (state !== 'playing' && state !== 'paused') return;
    const at = this.clip.now();
    this.clip.stop();
    if (state === 'playing') this.events.log('pause', at, this.eventFields);
    this.setBusy(false);
    this.onState('stopped');
  }
}
