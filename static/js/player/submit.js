// Sending a page's answers: one POST with the CSRF token, retried with backoff on network errors, 5xx and replies
// cut short (the server answers a repeat of saved answers with already_saved), until the server either takes
// them (its next_url) or refuses them with a 4xx (its message and code); and AnswerPanel, what the answer panels
// of every page (rating.js, slider.js) share around it. No dependencies.

const SUBMIT_RETRY_MS = [1000, 2000, 4000, 8000, 16000]; // then every 16 s until the server answers

const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

/**
 * The server's refusal ({"error": message, "code": key, ...}) as {message, code, body}; the status line when
 * the body says nothing.
 */
export async function refusal(response) {
  try {
    const body = await response.json();
    if (typeof body.error === 'string') return { message: body.error, code: body.code ?? null, body };
  } catch {
    // not JSON: fall through to the status line
  }
  return { message: `HTTP ${response.status}`, code: null, body: null };
}

/**
 * POST `body` (a JSON string) to `url` until the server answers it: resolves to {nextUrl} when it was taken,
 * or {refused: {message, code, body}} for a 4xx. `onRetrying()` runs before each wait for a retry.
 */
export async function postAnswers(url, csrfToken, body, { onRetrying = () => {} } = {}) {
  for (let attempt = 0; ; attempt += 1) {
    let response = null;
    try {
      response = await fetch(url, {
        method: 'POST',
        credentials: 'same-origin',
        headers: { 'Content-Type': 'application/json', 'X-CSRFToken': csrfToken },
        body,
      });
    } catch {
      response = null; // network error: retried below
    }
    if (response !== null && response.ok) {
      // A reply cut short is retried like a lost one.
      const reply = await response.json().catch(() => null);
      if (reply !== null && typeof reply.next_url === 'string') return { nextUrl: reply.next_url, reply };
      response = null;
    }
    if (response !== null && response.status < 500) return { refused: await refusal(response) };
    onRetrying();
    await sleep(SUBMIT_RETRY_MS[Math.min(attempt, SUBMIT_RETRY_MS.length - 1)]);
  }
}

/**
 * What every page's answer panel shares (rating.js's RatingPanel, slider.js's SliderPanel): the submit button,
 * disabled until the panel opens it, the message line beside it (`say(key)`: a text of the page's Texts), the
 * time of the page's first complete playback (`firstEndMs`, set by the panel) and one submission (`send`).
 * Hooks: `onSending()` is awaited before the first attempt (the page delivers its playback events, which the
 * server checks the answers against), `onRefused(code, body)` hears a refusal (e.g. `listen_first`, with the
 * server's body), `onSaved()` runs before leaving the page. A press of the button calls the panel's `submit()`.
 */
export class AnswerPanel {
  constructor({ submitButton, status, texts, submitUrl, csrfToken, onSending, onRefused, onSaved }) {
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
    submitButton.addEventListener('click', () => this.submit());
  }

  say(key) {
    this.texts.show(this.status, key);
  }

  /**
   * Post {answers, response_time_ms} (time from the end of the first complete playback) until the server answers:
   * taken, the page goes to next_url; refused (a 4xx), the server's message is shown beside the button and the
   * answers open again. `setLocked(locked)` locks and unlocks the answers, which stay on screen but cannot change
   * while they are being saved.
   */
  async send(answers, setLocked) {
    this.saving = true;
    const body = JSON.stringify({
      answers,
      response_time_ms: Math.round(performance.now() - this.firstEndMs),
    });
    setLocked(true);
    this.submitButton.setAttribute('aria-disabled', 'true');
    this.say('saving');
    await this.onSending();
    const outcome = await postAnswers(this.submitUrl, this.csrfToken, body, {
      onRetrying: () => this.say('save_failed_retrying'),
    });
    if (outcome.nextUrl !== undefined) {
      this.onSaved();
      window.location.assign(outcome.nextUrl);
      return;
    }
    const { message, code, body: reply } = outcome.refused;
    this.saving = false;
    setLocked(false);
    this.submitButton.setAttribute('aria-disabled', 'false');
    this.status.textContent = message;
    this.onRefused(code, reply);
  }
}
