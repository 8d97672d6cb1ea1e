// The answers of one slider page (HEMVIP-like): a 0-100 slider per slot, each locked until its own stimulus
// has played to its end (the page calls `unlock(slot)`), counted as answered once it was moved or its value
// confirmed (a click on it, Enter or Space: the value it starts at is no answer), each announced with its band
// (Bad, Poor, Fair, Good, Excellent); the submit button opens when every slider is answered, and the answers
// are posted with retries (submit.js's AnswerPanel). Messages go to the line beside the submit button. The page
// hands it the texts (text.js's Texts).
import { AnswerPanel } from './submit.js';

const CONFIRM_KEYS = new Set(['Enter', ' ']);

/** The band label of `value` among `bands` [{min, max, label}], or '' outside them all. */
export function bandOf(bands, value) {
  return bands.find((band) => band.min <= value && value <= band.max)?.label ?? '';
}

/** The sliders (`input[type=range][data-slot]`, each in its `.slot`) under `root`, with their values (`output`). */
export class SliderForm {
  constructor(root, bands, { onAnswered = () => {}, onSet = () => {} } = {}) {
    this.bands = bands;
    this.sliders = [...root.querySelectorAll('input[type="range"][data-slot]')];
    this.outputs = new Map([...root.querySelectorAll('output[data-slot]')].map((out) => [out.dataset.slot, out]));
    this.answered = new Set();
    this.onAnswered = onAnswered;
    this.onSet = onSet;
    for (const slider of this.sliders) {
      slider.disabled = true;
      this.describe(slider);
      slider.addEventListener('input', () => this.answer(slider));
      // A click that leaves the thumb where it was, or Enter/Space, confirms the value shown.
      slider.addEventListener('pointerup', () => this.answer(slider));
      slider.addEventListener('keydown', (event) => {
        if (CONFIRM_KEYS.has(event.key)) {
          event.preventDefault();
          this.answer(slider);
        }
      });
    }
  }

  slider(slot) {
    const found = this.sliders.find((slider) => slider.dataset.slot === slot);
    if (found === undefined) throw new RangeError(`slot "${slot}": the page has no slider for it`);
    return found;
  }

  get slots() {
    return this.sliders.map((slider) => slider.dataset.slot);
  }

  /** What a screen reader says and the eye reads: the value and its band, or that it is not yet rated. */
  describe(slider) {
    const value = Number(slider.value);
    const rated = this.answered.has(slider.dataset.slot);
    const band = bandOf(this.bands, value);
    slider.setAttribute('aria-valuetext', `${value} ${band}`.trim());
    const output = this.outputs.get(slider.dataset.slot);
    if (output !== undefined) output.textContent = rated ? String(value) : '–';
    slider.closest('.slot')?.classList.toggle('rated', rated);
  }

  answer(slider) {
    if (slider.disabled) return;
    const slot = slider.dataset.slot;
    const first = !this.answered.has(slot);
    this.answered.add(slot);
    slider.closest('.slot')?.classList.remove('unanswered');
    this.describe(slider);
    if (first) this.onAnswered(slot);
    this.onSet(slot, Number(slider.value));
  }

  unlock(slot) {
    this.slider(slot).disabled = false;
  }

  setDisabled(disabled, unlocked) {
    for (const slider of this.sliders) slider.disabled = disabled || !unlocked.has(slider.dataset.slot);
  }

  get complete() {
    return this.sliders.every((slider) => this.answered.has(slider.dataset.slot));
  }

  /** {slot1: 63, slot2: 20, ...} from the sliders. */
  answers() {
    return Object.fromEntries(this.sliders.map((slider) => [slider.dataset.slot, Number(slider.value)]));
  }
}

/**
 * The sliders, the submit button and the message line beside it (submit.js's AnswerPanel: the posting, its
 * retries and the refusals, whose code and body go to `onRefused(code, body)`, e.g. `listen_first` naming the
 * slot the server has not seen played). `onSet(slot, value)` hears every value set or confirmed (the page keeps
 * a draft on the server).
 */
export class SliderPanel extends AnswerPanel {
  constructor({ root, bands, onSet, ...options }) {
    super(options);
    this.form = new SliderForm(root, bands, { onAnswered: () => this.update(), onSet });
    this.unlockedSlots = new Set();
    this.update();
  }

  /** Slot `slot`'s stimulus reached its end: its slider opens (later ends change nothing). */
  unlock(slot) {
    if (this.firstEndMs === null) this.firstEndMs = performance.now();
    if (this.unlockedSlots.has(slot)) return;
    this.unlockedSlots.add(slot);
    if (!this.saving) this.form.unlock(slot);
    this.update();
  }

  unlocked(slot) {
    return this.unlockedSlots.has(slot);
  }

  /**
   * After a reload: the server has seen `slot` played to the end, and keeps `value` (null: none) as its draft.
   * The response time then runs from the reload (the server's runs from the end it saw, so it is longer).
   */
  restore(slot, value) {
    this.unlock(slot);
    if (value === null || value === undefined) return;
    const slider = this.form.slider(slot);
    slider.value = String(value);
    this.form.answered.add(slot); // the server has it already: no draft to send
    this.form.describe(slider);
    this.update();
  }

  /** The submit button opens once every slider is answered; until then the line beside it says what is left. */
  update() {
    if (this.saving) return;
    const complete = this.form.complete;
    this.submitButton.disabled = !complete;
    if (complete && this.texts.shows(this.status, 'rate_all')) this.status.textContent = '';
    else if (!complete && this.status.textContent === '') this.say('rate_all');
  }

  async submit() {
    if (this.saving || !this.form.complete) return;
    await this.send(this.form.answers(), (locked) => this.form.setDisabled(locked, this.unlockedSlots));
  }
}
