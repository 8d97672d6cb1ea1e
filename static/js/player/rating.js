// The answers of one trial page: the native radio groups under the characters (the side-by-side page) or the one
// preference group under the pair (the pairwise page), locked until the first playback has reached its end (the
// page calls `unlock()`), checked for unanswered groups on submit, and posted to the page's submit URL with
// retries (submit.js's AnswerPanel) while the answers stay on screen. Its messages go to the line beside the
// submit button. The page hands it the texts (text.js's Texts).

import { AnswerPanel } from './submit.js';

/** The radio groups (`fieldset.rating` with data-question, and data-position on the side-by-side page). */
export class RatingForm {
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

  firstUnanswered() {
    return this.fieldsets.find((fieldset) => fieldset.querySelector('input:checked') === null) ?? null;
  }

  markUnanswered() {
    for (const fieldset of this.fieldsets) {
      fieldset.classList.toggle('unanswered', fieldset.querySelector('input:checked') === null);
    }
  }

  /**
   * From the checked radios: {left: {Q1: 5, ...}, centre: {...}, right: {...}} for groups with a position,
   * {Q1: 2} for those without (the pairwise page's preference).
   */
  answers() {
    const answers = {};
    for (const fieldset of this.fieldsets) {
      const { position, question } = fieldset.dataset;
      const value = Number.parseInt(fieldset.querySelector('input:checked').value, 10);
      if (position === undefined) answers[question] = value;
      else {
        answers[position] ??= {};
        answers[position][question] = value;
      }
    }
    return answers;
  }
}

/**
 * The form, its submit button and the message line beside it (submit.js's AnswerPanel: the posting, its retries
 * and the refusals). A 4xx shows the server's message (e.g. that the trial was not listened to) and unlocks the
 * answers. `missingKey` is the text that asks for the unanswered groups.
 */
export class RatingPanel extends AnswerPanel {
  constructor({ root, missingKey, ...options }) {
    super(options);
    this.form = new RatingForm(root);
    this.missingKey = missingKey ?? 'answer_all';
    this.form.setDisabled(true);
    root.addEventListener('change', (event) => {
      // The request to answer everything has done its job once nothing is left unanswered.
      if (
        event.target.closest('fieldset.rating') &&
        this.texts.shows(this.status, this.missingKey) &&
        !this.form.firstUnanswered()
      ) {
        this.status.textContent = '';
      }
    });
  }

  /** Whether the first playback has reached its end (the answers are open from then on). */
  get unlocked() {
    return this.firstEndMs !== null;
  }

  /** Open the answers at the end of the first complete playback; later ends change nothing. */
  unlock() {
    if (this.unlocked) return;
    this.firstEndMs = performance.now();
    this.form.setDisabled(false);
    this.submitButton.disabled = false;
  }

  async submit() {
    if (this.saving || !this.unlocked) return;
    const missing = this.form.firstUnanswered();
    if (missing !== null) {
      this.form.markUnanswered();
      this.say(this.missingKey);
      missing.querySelector('input').focus();
      return;
    }
    await this.send(this.form.answers(), (locked) => this.form.setDisabled(locked));
  }
}
