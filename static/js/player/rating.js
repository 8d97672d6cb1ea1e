// The ratings of one trial page: the native radio groups under the characters, locked until the first playback
// has reached its end (the page calls `unlock()`), checked for unanswered groups on submit, and posted to the
// trial's submit URL with retries while the answers stay on screen. Its messages go to the line beside the
// submit button. No imports: the page hands it the texts (text.js's Texts).

const SUBMIT_RETRY_MS = [1000, 2000, 4000, 8000, 16000]; // then every 16 s until the server answers

const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

/** The server's refusal ({"error": message, "code": key}) as {message, code}; the status line when the body
 * says nothing. */
async function refusal(response) {
  try {
    const body = await response.json();
    if (typeof body.error === 'string') return { message: body.error, code: body.code ?? null };
  } catch {
    // not JSON: fall through to the status line
  }
  return { message: `HTTP ${response.status}`, code: null };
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
 * The form, its submit button and the message line beside it. Posts {answers, response_time_ms} (time from
 * the end of the first complete playback) with the CSRF token; network errors, 5xx and replies cut short are
 * retried with backoff, a 4xx shows the server's message (e.g. that the trial was not listened to) and unlocks
 * the answers, success goes to next_url. `onSending` is awaited before the first attempt (the page delivers its
 * playback events, which the server checks the answers against), `onRefused(code)` hears the key of a refusal
 * and `onSaved` runs before leaving the page.
 */
export class RatingPanel {
  constructor({ root, submitButton, status, texts, submitUrl, csrfToken, onSending, onRefused, onSaved }) {
    this.form = new RatingForm(root);
    this.submitButton = submitButton;
    this.status = status;
    this.texts = texts;
    this.submitUrl = submitUrl;
    this.csrfToken = csrfToken;
    this.onSending = onSending;
    this.onRefused = onRefused;
    this.onSaved = onSaved;
    this.firstEndMs = null;
    this.saving = false;
    submitButton.disabled = true;
    this.form.setDisabled(true);
    root.addEventListener('change', (event) => {
      // The request to answer everything has done its job once nothing is left unanswered.
      if (
        event.target.closest('fieldset.rating') &&
        texts.shows(status, 'answer_all') &&
        !this.form.firstUnanswered()
      ) {
        this.status.textContent = '';
      }
    });
    submitButton.addEventListener('click', () => this.submit());
  }

  say(key) {
    this.texts.show(this.status, key);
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
      this.say('answer_all');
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
    this.say('saving');
    await this.onSending();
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
        const { message, code } = await refusal(response);
        this.status.textContent = message;
        this.form.setDisabled(false);
        this.submitButton.setAttribute('aria-disabled', 'false');
        this.saving = false;
        this.onRefused(code);
        return;
      }
      this.say('save_failed_retrying');
      await sleep(SUBMIT_RETRY_MS[Math.min(attempt, SUBMIT_RETRY_MS.length - 1)]);
    }
  }
}
