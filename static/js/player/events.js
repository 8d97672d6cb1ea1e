// The playback event log of one trial page: play, pause, ended, replay, visibility changes and load errors with
// performance.now() and the audio time, batched to the trial's events URL, retried on network errors and 5xx,
// and sent with sendBeacon when the page goes away. The starts and ends of playback leave at once: the server
// times the listening by their arrival, and accepts the answers only once both are in. The event types and the
// batch size are the server's, from the page's config (`limits`); there is no copy of them here. No
// dependencies.

const EVENT_FLUSH_MS = 2000; // a lone event waits at most this long for company
const EVENT_BATCH = 8; // this many queued events are sent at once
const RETRY_FIRST_MS = 1000;
const RETRY_MAX_MS = 30000;
// Sent without waiting for company: the server measures the time between a play and its end as they arrive.
const URGENT_TYPES = new Set(['play', 'replay', 'ended']);

/**
 * The limits the server enforces on event batches, checked: {eventTypes: Set, maxPerBatch, slots}; `slots` is
 * the Set of slot names every event must carry (the slider page's `limits.slot_required` and `limits.slots`),
 * or null where an event carries none. A page without them cannot log anything the server would take, so it
 * is refused at once, naming the key.
 */
export function eventLimits(limits) {
  const where = '#trial-config limits';
  if (limits === null || typeof limits !== 'object') throw new Error(`${where}: missing (got ${limits})`);
  const types = limits.event_types;
  if (!Array.isArray(types) || types.length === 0 || !types.every((type) => typeof type === 'string')) {
    throw new Error(`${where}.event_types: must be a non-empty list of names, got ${JSON.stringify(types)}`);
  }
  const maxPerBatch = limits.max_events_per_batch;
  if (!Number.isInteger(maxPerBatch) || maxPerBatch < 1) {
    throw new Error(`${where}.max_events_per_batch: must be a whole number >= 1, got ${JSON.stringify(maxPerBatch)}`);
  }
  let slots = null;
  if (limits.slot_required === true) {
    if (!Array.isArray(limits.slots) || limits.slots.length === 0) {
      throw new Error(`${where}.slots: must list the slot names when slot_required, got ${JSON.stringify(limits.slots)}`);
    }
    slots = new Set(limits.slots);
  }
  return { eventTypes: new Set(types), maxPerBatch, slots };
}

/** Batched, fire-and-forget with retry; `beacon()` hands whatever is queued to sendBeacon. */
export class EventLog {
  constructor(url, csrfToken, limits) {
    const { eventTypes, maxPerBatch, slots } = eventLimits(limits);
    this.slots = slots;
    this.url = url;
    this.csrfToken = csrfToken;
    this.eventTypes = eventTypes;
    this.maxPerBatch = maxPerBatch;
    this.queue = [];
    this.inFlight = false;
    this.retryMs = RETRY_FIRST_MS;
    this.timer = null;
  }

  /** Queue one event; `fields` are the page's own keys for it (the slot of a page with several stimuli). */
  log(type, audioTimeS, fields = {}) {
    // The server refuses a whole batch over one unknown type (a 4xx, not retried), so refuse it here instead.
    if (!this.eventTypes.has(type)) {
      throw new Error(`event type "${type}" is not one the server takes: ${[...this.eventTypes].join(', ')}`);
    }
    // The server wants a slot on every event of a slider page, and none on any other page.
    if (this.slots !== null && !this.slots.has(fields.slot)) {
      throw new Error(`event ${type}: slot "${fields.slot}" is not one of the page's: ${[...this.slots].join(', ')}`);
    }
    if (this.slots === null && fields.slot !== undefined) {
      throw new Error(`event ${type}: this page's events carry no slot, got "${fields.slot}"`);
    }
    const tClientMs = Math.round(performance.now() * 10) / 10;
    this.queue.push({ ...fields, type, t_client_ms: tClientMs, audio_time_s: audioTimeS });
    if (URGENT_TYPES.has(type) || this.queue.length >= Math.min(EVENT_BATCH, this.maxPerBatch)) this.flush();
    else if (this.timer === null) this.timer = setTimeout(() => this.flush(), EVENT_FLUSH_MS);
  }

  /**
   * Until every queued event has been delivered (or refused with a 4xx), at most `timeoutMs`: the answers are
   * sent after the events that make them acceptable. Resolves to whether the queue is empty.
   */
  async drain(timeoutMs) {
    const deadline = performance.now() + timeoutMs;
    while ((this.queue.length > 0 || this.inFlight) && performance.now() < deadline) {
      if (this.inFlight) await this.sending;
      else await this.flush();
      if (this.queue.length > 0 && !this.inFlight) {
        // Delivery failed and waits for its retry: wait with it, within the deadline.
        const waitMs = Math.min(this.retryMs, Math.max(0, deadline - performance.now()));
        await new Promise((resolve) => setTimeout(resolve, waitMs));
      }
    }
    return this.queue.length === 0 && !this.inFlight;
  }

  flush() {
    clearTimeout(this.timer);
    this.timer = null;
    if (this.inFlight || this.queue.length === 0) return this.sending ?? Promise.resolve();
    this.sending = this.send(this.queue.splice(0, this.maxPerBatch));
    return this.sending;
  }

  async send(batch) {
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
      this.retryMs = RETRY_FIRST_MS;
      if (this.queue.length > 0) this.timer = setTimeout(() => this.flush(), 0);
    } catch {
      this.queue.unshift(...batch);
      this.timer = setTimeout(() => this.flush(), this.retryMs);
      this.retryMs = Math.min(this.retryMs * 2, RETRY_MAX_MS);
    } finally {
      this.inFlight = false;
    }
  }

  beacon() {
    while (this.queue.length > 0) {
      const events = this.queue.splice(0, this.maxPerBatch);
      const body = JSON.stringify({ events, csrf_token: this.csrfToken });
      navigator.sendBeacon(this.url, new Blob([body], { type: 'application/json' }));
    }
  }
}
