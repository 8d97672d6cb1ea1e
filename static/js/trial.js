// A page with one play button and one clock for all its stimuli: the side-by-side trial (2-4 figures, the
// paper's three) and the pairwise page (two). Wires the player's modules (static/js/player/): loads the speech
// (clock.js) and the motions (bvh.js) or videos (video.js: muted, held to the speech's clock), fetched by
// trial-files.js with a progress bar; draws the stage (stage.js) on every frame at the audio clock's time;
// logs playback (events.js, playback.js) and hands the end of the first playback to the answers (rating.js);
// what every trial page does around its player is page.js's. Playback messages go beside the play button,
// messages about the answers beside the submit button (text.js).
// Loaded as an ES module by templates/trial.html and templates/pairwise.html (participant
// pages and the researcher's preview); talks to the study backend only through #trial-config and its URLs.
import { MotionError, parseMotion } from './player/bvh.js';
import { AudioClock } from './player/clock.js';
import { prefetch } from './player/loading.js';
import {
  EVENTS_DRAIN_MS,
  exposeState,
  failureNotice,
  followPage,
  loadFailed,
  openEventLog,
  startPage,
} from './player/page.js';
import { Playback } from './player/playback.js';
import { RatingPanel } from './player/rating.js';
import { configFigure, POSITIONS, Stage } from './player/stage.js';
import { Texts } from './player/text.js';
import { VideoClip, VideosOnClock } from './player/video.js';
import { trialFiles } from './trial-files.js';

function runTrial(config) {
  const texts = new Texts(config.text, config.phrases);
  const positions = config.positions ?? POSITIONS;
  const canvas = document.getElementById('stage');
  const playButton = document.getElementById('play');
  const status = document.getElementById('status');
  const loading = document.getElementById('loading');
  const playLabel = [...playButton.childNodes].map((node) => node.cloneNode(true));
  const say = (key) => texts.show(status, key);
  const sayFailed = failureNotice(config, loading, status);
  playButton.disabled = true;
  // Without the server's limits no event could be logged; say so on the page rather than play unlogged.
  const events = openEventLog(config, sayFailed);
  let playback = null;
  const answers = new RatingPanel({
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
    missingKey: config.protocol === 'pairwise' ? 'choose_all' : 'answer_all',
  });

  let stage = null;
  let videos = null;
  let clock = null;
  let frames = 0;
  let dirty = true;
  // For the browser test, no condition information: clockReadMs is the performance.now() at which audioTime
  // was read, so that the test can set it against the audio context's own clock.
  const state = {
    loaded: false,
    audioTime: 0,
    durationS: 0,
    mixerTimes: positions.map(() => 0),
    videoTimes: [],
    ended: false,
    frames: 0,
    clockReadMs: 0,
  };
  exposeState(() => ({ ...state, mixerTimes: [...state.mixerTimes], videoTimes: [...state.videoTimes] }));

  // `label`: a key of the config's texts, or null for the definition's play label.
  const showLabel = (label) => {
    if (label === null) playButton.replaceChildren(...playLabel.map((node) => node.cloneNode(true)));
    else texts.show(playButton, label);
  };

  const tick = () => {
    if (clock !== null && (clock.moving || dirty)) {
      const clockReadMs = performance.now();
      const t = clock.now();
      if (stage !== null) {
        stage.setTime(t);
        stage.render();
        state.mixerTimes = stage.mixerTimes;
      }
      if (videos !== null) {
        videos.follow();
        state.videoTimes = videos.videos.map((video) => video.currentTime);
      }
      frames += 1;
      dirty = false;
      Object.assign(state, { audioTime: t, frames, clockReadMs });
    }
    requestAnimationFrame(tick);
  };

  const onState = (now) => {
    dirty = true;
    if (now === 'playing') {
      state.ended = false;
      showLabel('playing');
      say(answers.unlocked ? 'playing' : 'listen_to_end');
    } else if (now === 'ended') {
      state.ended = true;
      showLabel('play_again');
      status.textContent = '';
    } else if (now === 'paused') {
      showLabel(null);
      status.textContent = '';
    } else if (now === 'blocked') {
      say('audio_blocked');
    }
  };

  playButton.addEventListener('click', () => playback?.press());
  followPage({
    events,
    canvas,
    now: () => (clock === null ? 0 : clock.now()),
    // Speech without the motion is no trial: both are held while the page is hidden; the participant resumes.
    hold: () => (playback === null ? null : playback.hold()),
    onResize: () => {
      if (stage === null) return;
      stage.resize();
      dirty = true;
    },
  });

  /** The speech of the page: the one clock of every figure. */
  const loadSpeech = (files) => {
    const audio = files.find((file) => file.role === 'audio');
    if (audio === undefined) throw new MotionError('the page lists no speech to play its figures with');
    clock = new AudioClock();
    return clock.load(audio.bytes); // decoded off the main thread while the motions are parsed here
  };

  const loadMotions = async (files) => {
    const motionFiles = files.filter((file) => file.role === 'motion');
    if (motionFiles.length !== positions.length) {
      throw new MotionError(`the page lists ${motionFiles.length} motions for ${positions.length} positions`);
    }
    const figure = configFigure(config);
    const decoded = loadSpeech(files);
    const decoder = new TextDecoder();
    const motions = motionFiles.map((file, k) => parseMotion(decoder.decode(file.bytes), `${positions[k]} motion`));
    await decoded;
    stage = new Stage(canvas, motions, { figure });
  };

  const loadVideos = async (files) => {
    const videoFiles = files.filter((file) => file.role === 'video');
    if (videoFiles.length !== positions.length) {
      throw new Error(`the page lists ${videoFiles.length} videos for ${positions.length} positions`);
    }
    const decoded = loadSpeech(files);
    canvas.hidden = true;
    const clips = videoFiles.map((file, k) => {
      const element = document.querySelector(`video[data-position="${positions[k]}"]`);
      if (element === null) throw new Error(`the page has no video element for position ${positions[k]}`);
      element.hidden = false;
      return new VideoClip(element, { muted: true });
    });
    await Promise.all(
      clips.map((clip, k) => {
        const blob = new Blob([videoFiles[k].bytes], { type: videoFiles[k].type });
        return clip.load(URL.createObjectURL(blob), `${positions[k]} video`);
      }),
    );
    await decoded;
    videos = new VideosOnClock(clock, clips);
    clock = videos;
  };

  const load = async () => {
    const files = await trialFiles; // fetched since the page was parsed (trial-files.js)
    if (files.some((file) => file.role === 'video')) await loadVideos(files);
    else await loadMotions(files);
    playback = new Playback({ button: playButton, clip: clock, events, onState, onEnded: () => answers.unlock() });
    loading.hidden = true;
    state.loaded = true;
    state.durationS = clock.durationS;
    dirty = true;
    playback.ready();
    prefetch(config.prefetch);
  };
  requestAnimationFrame(tick);
  load().catch(loadFailed(events, sayFailed));
}

startPage(runTrial);
