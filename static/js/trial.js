// The trial page: wires the player's modules (static/js/player/) for one trial. Loads the three BVH motions
// (bvh.js) and the speech (clock.js), fetched by trial-files.js with a progress bar, draws the stage (stage.js) on every frame
// at the audio clock's time, logs playback (events.js) and hands the end of the first playback to the ratings
// (rating.js). Playback messages go beside the play button, messages about the answers beside the submit
// button (text.js). Loaded as an ES module by templates/trial.html (participant trials and the researcher's
// preview); talks to the study backend only through #trial-config and its URLs.
import { MotionError, parseMotion } from './player/bvh.js';
import { AudioBlockedError, AudioClock } from './player/clock.js';
import { EventLog } from './player/events.js';
import { RatingPanel } from './player/rating.js';
import { POSITIONS, Stage } from './player/stage.js';
import { Texts } from './player/text.js';
import { trialFiles } from './trial-files.js';

// How long a submission waits for the playback events still on their way (the server checks the answers
// against them); past it the answers go anyway and the server's reply is shown.
const EVENTS_DRAIN_MS = 8000;

function prefetch(next) {
  if (!next) return;
  for (const url of [next.audio_url, ...next.motion_urls]) {
    // Reading the body puts the file in the HTTP cache (the server sends max-age); a failure here only costs the
    // next page a normal load, so it is not reported.
    fetch(url, { credentials: 'same-origin', priority: 'low' })
      .then((response) => response.arrayBuffer())
      .catch(() => {});
  }
}

function runTrial(config) {
  const texts = new Texts(config.text, config.phrases);
  const text = config.text;
  const canvas = document.getElementById('stage');
  const playButton = document.getElementById('play');
  const status = document.getElementById('status');
  const loading = document.getElementById('loading');
  const playLabel = [...playButton.childNodes].map((node) => node.cloneNode(true));
  const say = (key) => texts.show(status, key);
  const sayFailed = (error) => {
    loading.hidden = true;
    status.textContent = `${text.load_failed} (${error.message})`;
  };
  playButton.disabled = true;
  // Without the server's limits no event could be logged; say so on the page rather than play unlogged.
  let events;
  try {
    events = new EventLog(config.events_url, config.csrf_token, config.limits);
  } catch (error) {
    sayFailed(error);
    throw error;
  }
  const ratings = new RatingPanel({
    root: document,
    submitButton: document.getElementById('submit'),
    status: document.getElementById('submit-status'),
    texts,
    submitUrl: config.submit_url,
    csrfToken: config.csrf_token,
    onSending: () => events.drain(EVENTS_DRAIN_MS),
    // The server did not see this trial played to the end (e.g. after a reload): the way on is the play button.
    onRefused: (code) => {
      if (code === 'listen_first') playButton.focus();
    },
    onSaved: () => events.beacon(),
  });
  const clock = new AudioClock();

  let stage = null;
  let frames = 0;
  let dirty = true;
  // For the browser test, no condition information: clockReadMs is the performance.now() at which audioTime
  // was read, so that the test can set it against the audio context's own clock.
  const state = {
    loaded: false,
    audioTime: 0,
    durationS: 0,
    mixerTimes: [0, 0, 0],
    ended: false,
    frames: 0,
    clockReadMs: 0,
  };
  Object.defineProperty(window, 'trialState', {
    get: () => Object.freeze({ ...state, mixerTimes: [...state.mixerTimes] }),
    configurable: false,
  });

  // Busy controls stay focusable (aria-disabled) so keyboard focus is not thrown to the page body mid-trial.
  // `label`: a key of the config's texts, or null for the definition's play label.
  const setPlayBusy = (busy, label) => {
    playButton.setAttribute('aria-disabled', String(busy));
    if (label === null) playButton.replaceChildren(...playLabel.map((node) => node.cloneNode(true)));
    else if (label !== undefined) texts.show(playButton, label);
  };

  const tick = () => {
    if (stage !== null && (clock.moving || dirty)) {
      const clockReadMs = performance.now();
      const t = clock.now();
      stage.setTime(t);
      stage.render();
      frames += 1;
      dirty = false;
      Object.assign(state, { audioTime: t, mixerTimes: stage.mixerTimes, frames, clockReadMs });
    }
    requestAnimationFrame(tick);
  };

  clock.onended = () => {
    events.log('ended', clock.durationS);
    state.ended = true;
    dirty = true;
    setPlayBusy(false, 'play_again');
    ratings.unlock();
    status.textContent = '';
  };

  playButton.addEventListener('click', async () => {
    if (playButton.getAttribute('aria-disabled') === 'true' || stage === null) return;
    const replay = clock.state === 'ended';
    const resume = clock.state === 'paused';
    setPlayBusy(true);
    try {
      if (resume) await clock.resume();
      else await clock.start();
    } catch (error) {
      if (!(error instanceof AudioBlockedError)) throw error;
      say('audio_blocked');
      setPlayBusy(false);
      return;
    }
    events.log(replay ? 'replay' : 'play', clock.now());
    state.ended = false;
    setPlayBusy(true, 'playing');
    say(ratings.unlocked ? 'playing' : 'listen_to_end');
  });

  document.addEventListener('visibilitychange', async () => {
    const hidden = document.visibilityState === 'hidden';
    events.log(hidden ? 'visibility_hidden' : 'visibility_visible', clock.now());
    // Speech without the motion is no trial: hold both while the page is hidden; the participant resumes it.
    if (hidden && clock.state === 'playing') {
      await clock.pause();
      events.log('pause', clock.now());
      dirty = true; // draw the pose of the very moment the sound stopped
      setPlayBusy(false, null);
      status.textContent = '';
    }
    if (hidden) events.beacon();
  });
  window.addEventListener('pagehide', () => events.beacon());

  new ResizeObserver(() => {
    if (stage === null) return;
    stage.resize();
    dirty = true;
  }).observe(canvas);

  const load = async () => {
    if (config.motion_urls.length !== POSITIONS.length) {
      const n = config.motion_urls.length;
      throw new MotionError(`the trial lists ${n} motions, the stage shows ${POSITIONS.length}`);
    }
    const [audioBytes, ...motionBytes] = await trialFiles; // fetched since the page was parsed (trial-files.js)
    const decoded = clock.load(audioBytes); // decoded off the main thread while the motions are parsed here
    const decoder = new TextDecoder();
    const motions = motionBytes.map((bytes, k) => parseMotion(decoder.decode(bytes), `${POSITIONS[k]} motion`));
    await decoded;
    stage = new Stage(canvas, motions);
    loading.hidden = true;
    state.loaded = true;
    state.durationS = clock.durationS;
    dirty = true;
    playButton.disabled = false;
    setPlayBusy(false);
    prefetch(config.prefetch);
  };
  requestAnimationFrame(tick);
  load().catch((error) => {
    events.log('load_error', 0);
    events.flush();
    sayFailed(error);
    throw error;
  });
}

const configElement = document.getElementById('trial-config');
if (configElement !== null) runTrial(JSON.parse(configElement.textContent));
