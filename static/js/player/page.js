// What every trial page does around its player (trial.js: side-by-side and pairwise; sliders.js): read its
// #trial-config, open the event log or say that the page cannot run, log the page being hidden and shown (its
// sound held meanwhile), hand the log to sendBeacon on leaving, follow the canvas's size, report a failed
// load, and give the browser test its read-only `window.trialState`. Depends on events.js.
import { EventLog } from './events.js';

// How long a submission waits for the playback events still on their way (the server checks the answers
// against them); past it the answers go anyway and the server's reply is shown.
export const EVENTS_DRAIN_MS = 8000;

/** Run `run(config)` with the page's #trial-config, on a page that has one. */
export function startPage(run) {
  const configElement = document.getElementById('trial-config');
  if (configElement !== null) run(JSON.parse(configElement.textContent));
}

/** Says on the page that it cannot go on: the loading bar hidden, `load_failed` with the error in `status`. */
export function failureNotice(config, loading, status) {
  return (error) => {
    loading.hidden = true;
    status.textContent = `${config.text.load_failed} (${error.message})`;
  };
}

/** The page's event log; without the server's limits no event could be logged: said on the page, and thrown. */
export function openEventLog(config, sayFailed) {
  try {
    return new EventLog(config.events_url, config.csrf_token, config.limits);
  } catch (error) {
    sayFailed(error);
    throw error;
  }
}

/**
 * The page's life around its playback. Hidden or shown again: logged at the time `now()` gives, with
 * `fields()`; while hidden the sound is held (`hold()`: the promise of holding what plays, or null when nothing
 * does: speech without its motion is no stimulus) and the log goes out by beacon, as it does when the page is
 * left. `onResize()` runs whenever the canvas changes size.
 */
export function followPage({ events, canvas, now, fields = () => undefined, hold, onResize }) {
  document.addEventListener('visibilitychange', async () => {
    const hidden = document.visibilityState === 'hidden';
    events.log(hidden ? 'visibility_hidden' : 'visibility_visible', now(), fields());
    const holding = hidden ? hold() : null;
    if (holding !== null) await holding;
    if (hidden) events.beacon();
  });
  window.addEventListener('pagehide', () => events.beacon());
  new ResizeObserver(onResize).observe(canvas);
}

/** The end of a load that failed: logged at once (with `fields()`), said on the page, and thrown on. */
export function loadFailed(events, sayFailed, fields = () => undefined) {
  return (error) => {
    events.log('load_error', 0, fields());
    events.flush();
    sayFailed(error);
    throw error;
  };
}

/** `window.trialState` for the browser test: a frozen snapshot of `snapshot()` on every read, never replaced. */
export function exposeState(snapshot) {
  Object.defineProperty(window, 'trialState', {
    get: () => Object.freeze(snapshot()),
    configurable: false,
  });
}
