// The ratings of one trial page: the native radio groups under the characters, locked until the first playback
// has reached its end (the page calls `unlock()`), checked for unanswered groups on submit, and posted to the
// trial's submit URL with retries while the answers stay on screen. No dependencies.

const SUBMIT_RETRY_MS = [1000, 2000, 4000, 8000, 16000]; // then every 16 s until the server answers

const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

/** The server's message from a refusal ({"error": ...}), or the status line when the body says nothing. */
async function errorMessage(response) {
  try {
    const body = await response.json();
    if (typeof body.error === 'string') return body.error;
  } catch {
    // not JSON: fall through to the status line
  }
  return `HTTP ${response.status}`;
}

/** The radio groups (`fieldset.rating` with data-position and data-question) under `root`. */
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

/**
 * The form, its submit button and the status line's part in them. Posts {answers, response_time_ms} (time from
 * the end of the first complete playback) with the CSRF token; network errors, 5xx and replies cut short are
 * retried with backoff, a 4xx shows the server's message and unlocks the answers, success goes to next_url.
 * `onSending` runs before the first attempt and `onSaved` before leaving the page (the page flushes its events).
 */
export class RatingPanel {
  constructor({ root, submitButton, status, text, submitUrl, csrfToken, onSending, onSaved }) {
    this.form = new RatingForm(root);
    this.submitButton = submitButton;
    this.status = status;
    this.text = text;
    this.submitUrl = submitUrl;
    this.csrfToken = csrfToken;
    this.onSending = onSending;
    this.onSaved = onSaved;
    this.firstEndMs = null;
    this.saving = false;
    submitButton.disabled = true;
    this.form.setDisabled(true);
    root.addEventListener('change', (event) => {
      // The request to answer everything has done its job once nothing is left unanswered.
      if (
        event.target.closest('fieldset.rating') &&
        status.textContent === text.answer_all &&
        !this.form.firstUnanswered()
      ) {
        this.say('');
      }
    });
    submitButton.addEventListener('click', () => this.submit());
  }

  say(message) {
    this.status.textContent = message;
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
      this.say(this.text.answer_all);
      missing.querySelector('input').focus();
      return;
    }
    this.saving = true;
    const body = JSON.stringify({
      answers: this.form.answers(),
      response_time_ms: Math.round(performance.now() - this.firstEndMs),
    });
    // The answers stay on screen but cannot change while they are being saved.
    this.form.setDisabled(true);
    this.submitButton.setAttribute('aria-disabled', 'true');
    this.say(this.text.saving);
    this.onSending();
    for (let attempt = 0; ; attempt += 1) {
      let response = null;
      try {
        response = await fetch(this.submitUrl, {
          method: 'POST',
          credentials: 'same-origin',
          headers: { 'Content-Type': 'application/json', 'X-CSRFToken': this.csrfToken },
          body,
        });
      } catch {
        response = null; // network error: retried below
      }
      if (response !== null && response.ok) {
        // A reply cut short is retried like a lost one: the server answers a repeat with already_saved.
        const reply = await response.json().catch(() => null);
        if (reply !== null && typeof reply.next_url === 'string') {
          this.onSaved();
          window.location.assign(reply.next_url);
          return;
        }
        response = null;
      }
      if (response !== null && response.status < 500) {
        this.say(await errorMessage(response));
        this.form.setDisabled(false);
        this.submitButton.setAttribute('aria-disabled', 'false');
        this.saving = false;
        return;
      }
      this.say(this.text.save_failed_retrying);
      await sleep(SUBMIT_RETRY_MS[Math.min(attempt, SUBMIT_RETRY_MS.length - 1)]);
    }
  }
}
