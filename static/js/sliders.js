// The slider page (HEMVIP-like): K slots, each with its own play button, its stimulus (a motion drawn on the one
// canvas with its speech or silently on a clock of its own, or a video with its own sound) and a 0-100 slider
// that opens once that stimulus has played to its end. One slot plays at a time: pressing another's button
// ends the one playing; the view shows the slot last played. Every event carries its slot; each slider's
// value is kept on the server as a draft as it is set (a reload restores it), and the page's answers are
// submitted together (slider.js); what every trial page does around its player is page.js's. Loaded as an ES
// module by templates/sliders.html; talks to the study backend only through #trial-config and its URLs.
import { MotionError, parseMotion } from './player/bvh.js';
import { AudioClock, audioContext } from './player/clock.js';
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
import { SliderPanel } from './player/slider.js';
import { configFigure, Stage } from './player/stage.js';
import { Texts } from './player/text.js';
import { VideoClip, VideosOnClock } from './player/video.js';
import { trialFiles } from './trial-files.js';

// A slider's draft goes to the server once its value has rested this long (arrow keys move it a step a press).
const DRAFT_DELAY_MS = 400;

/** POST a slider's value as a draft; resolves to null when stored (or lost on the way), else the refusal. */
async function storeValue(url, csrfToken, slot, value) {
  let response;
  try {
    response = await fetch(url, {
      method: 'POST',
      credentials: 'same-origin',
      headers: { 'Content-Type': 'application/json', 'X-CSRFToken': csrfToken },
      body: JSON.stringify({ slot, value }),
    });
  } catch {
    return null; // a draft only: the submission carries every value again
  }
  if (response.ok || response.status >= 500) return null;
  try {
    const body = await response.json();
    return { message: typeof body.error === 'string' ? body.error : `HTTP ${response.status}`, code: body.code };
  } catch {
    return { message: `HTTP ${response.status}`, code: null };
  }
}

function runSliders(config) {
  const texts = new Texts(config.text, config.phrases);
  const slots = config.slots;
  const names = slots.map((slot) => slot.slot);
  const canvas = document.getElementById('stage');
  const status = document.getElementById('status');
  const submitStatus = document.getElementById('submit-status');
  const loading = document.getElementById('loading');
  const shownLabel = document.getElementById('shown-slot');
  const columns = names.map((name) => document.querySelector(`.slot[data-slot="${name}"]`));
  const buttons = names.map((name) => document.querySelector(`button.play-slot[data-slot="${name}"]`));
  const sayFailed = failureNotice(config, loading, status);
  const events = openEventLog(config, sayFailed);

  let active = null; // the slot index shown (and playing, or last played)
  const playbacks = [];
  const fieldsOf = (k) => ({ slot: names[k] });
  // Page-wide events (visibility, load errors) are about the slot playing, or the first.
  const pageFields = () => fieldsOf(active ?? 0);

  const draftTimers = new Map();
  const sendDraft = async (slot) => {
    draftTimers.delete(slot);
    // The server takes a value only after it has the slot's end: that event leaves first.
    await events.drain(EVENTS_DRAIN_MS);
    const value = Number(panel.form.slider(slot).value);
    const refused = await storeValue(config.value_url, config.csrf_token, slot, value);
    if (refused === null) return;
    submitStatus.textContent = refused.message;
    if (refused.code === 'listen_first') {
      columns[names.indexOf(slot)].classList.add('unanswered');
      buttons[names.indexOf(slot)].focus();
    }
  };
  const panel = new SliderPanel({
    root: document,
    bands: config.scale.bands,
    submitButton: document.getElementById('submit'),
    status: submitStatus,
    texts,
    submitUrl: config.submit_url,
    csrfToken: config.csrf_token,
    // A draft on the server for a reload, once the value has rested (arrow keys move it a step a press).
    onSet: (slot) => {
      clearTimeout(draftTimers.get(slot));
      draftTimers.set(slot, setTimeout(() => sendDraft(slot), DRAFT_DELAY_MS));
    },
    onSending: () => {
      // The submission carries every value: the drafts still waiting are not needed any more.
      for (const timer of draftTimers.values()) clearTimeout(timer);
      draftTimers.clear();
      return events.drain(EVENTS_DRAIN_MS);
    },
    onRefused: (code, reply) => {
      // The server has not seen some slot played to the end: take the participant to that slot's button.
      const k = reply && typeof reply.slot === 'string' ? names.indexOf(reply.slot) : -1;
      if (code === 'listen_first' && k >= 0) {
        columns[k].classList.add('unanswered');
        buttons[k].focus();
      }
    },
    onSaved: () => events.beacon(),
  });
  let stage = null;
  const characterOf = new Map(); // slot index -> its character on the stage
  let dirty = true;
  let frames = 0;
  const state = { loaded: false, shown: null, playing: null, frames: 0, slots: [] };
  const slotState = (k) => {
    const clip = playbacks[k]?.clip;
    return {
      slot: names[k],
      kind: slots[k].kind,
      clip: clip?.state ?? 'loading',
      time: clip?.now() ?? 0,
      durationS: clip?.durationS ?? 0,
      nEnded: playbacks[k]?.nEnded ?? 0,
      mixerTime: characterOf.has(k) && stage !== null ? stage.characters[characterOf.get(k)].mixer.time : null,
    };
  };
  // For the browser test; no condition information.
  exposeState(() => ({ ...state, slots: names.map((_, k) => slotState(k)) }));

  const videoElement = (k) => document.querySelector(`video[data-slot="${names[k]}"]`);

  /** The view shows slot k: its figure on the canvas, or its video; the others' videos are hidden. */
  const show = (k) => {
    active = k;
    state.shown = names[k];
    columns.forEach((column, j) => column.classList.toggle('shown', j === k));
    shownLabel.hidden = false;
    shownLabel.textContent = String(k + 1);
    for (const [j, slot] of slots.entries()) {
      if (slot.kind === 'video') videoElement(j).hidden = j !== k;
    }
    canvas.hidden = slots[k].kind === 'video';
    if (stage !== null && characterOf.has(k)) stage.show(characterOf.get(k));
    dirty = true;
  };

  // Beside the view while nothing plays: what opens the sliders still locked.
  const sayIdle = () => {
    if (names.some((name) => !panel.unlocked(name))) texts.show(status, 'listen_each');
    else status.textContent = '';
  };
  const onState = (k) => (now) => {
    dirty = true;
    columns[k].classList.toggle('playing', now === 'playing');
    const playing = playbacks.findIndex((playback) => playback.playing);
    state.playing = playing >= 0 ? names[playing] : null;
    if (now === 'playing') texts.show(status, panel.unlocked(names[k]) ? 'playing' : 'listen_to_end');
    else if (now === 'blocked') texts.show(status, 'audio_blocked');
    else if (state.playing === null) sayIdle();
  };

  const press = async (k) => {
    if (playbacks[k] === undefined || playbacks[k].busy) return;
    for (const [j, playback] of playbacks.entries()) if (j !== k) playback.interrupt();
    show(k);
    await playbacks[k].press();
  };
  buttons.forEach((button, k) => button.addEventListener('click', () => press(k)));

  // The slot and clip time last drawn: a frame is drawn whenever either changed. Not gated on the clip's
  // `moving`, which a read of its time elsewhere (the state below) can end before its last time was drawn.
  let drawnSlot = null;
  let drawnTimeS = -1;
  const tick = () => {
    if (active !== null) playbacks[active]?.clip.follow?.();
    if (active !== null && characterOf.has(active) && stage !== null) {
      const timeS = playbacks[active].clip.now();
      if (dirty || timeS !== drawnTimeS || active !== drawnSlot) {
        stage.setTime(timeS, characterOf.get(active));
        stage.render();
        [drawnSlot, drawnTimeS] = [active, timeS];
        frames += 1;
        state.frames = frames;
      }
    } else if (dirty && stage !== null) {
      stage.render();
    }
    dirty = false;
    requestAnimationFrame(tick);
  };

  followPage({
    events,
    canvas,
    now: () => (active === null ? 0 : playbacks[active].clip.now()),
    fields: pageFields,
    // Speech without its motion is no stimulus: the one playing is held while the page is hidden.
    hold: () => (active === null ? null : playbacks[active].hold()),
    onResize: () => {
      if (stage === null) return;
      stage.resize();
      dirty = true;
    },
  });

  const load = async () => {
    const files = await trialFiles; // fetched since the page was parsed (trial-files.js)
    const fileOf = (k, role) => files.find((file) => file.index === k && file.role === role);
    const context = slots.some((slot) => slot.kind !== 'video' || slot.audio_url) ? audioContext() : null;
    const decoder = new TextDecoder();
    const motions = [];
    const clips = await Promise.all(
      slots.map(async (slot, k) => {
        const audio = fileOf(k, 'audio');
        if (slot.kind === 'video') {
          const element = document.querySelector(`video[data-slot="${slot.slot}"]`);
          const file = fileOf(k, 'video');
          if (element === null || file === undefined) throw new Error(`${slot.slot}: no video element or file`);
          const clip = new VideoClip(element, { muted: slot.muted === true });
          await clip.load(URL.createObjectURL(new Blob([file.bytes], { type: file.type })), `${slot.slot} video`);
          if (audio === undefined) return clip; // synced to nothing but its own sound (or muted, on its own clock)
          // A clip of its own (a check's spoken instruction): the video, muted, follows that clip's clock.
          const clock = new AudioClock({ context });
          await clock.load(audio.bytes);
          return new VideosOnClock(clock, [clip]);
        }
        const file = fileOf(k, 'motion');
        if (file === undefined) throw new MotionError(`${slot.slot}: the page lists no motion for it`);
        const motion = parseMotion(decoder.decode(file.bytes), `${slot.slot} motion`);
        characterOf.set(k, motions.length);
        motions.push(motion);
        const clock = new AudioClock({ context });
        // Without speech the motion plays on a silent clock of its own length (GENEA's human-likeness).
        if (audio === undefined) clock.loadSilence(motion.durationS);
        else await clock.load(audio.bytes);
        return clock;
      }),
    );
    if (motions.length > 0) stage = new Stage(canvas, motions, { figure: configFigure(config), layout: 'single' });
    else canvas.hidden = true;
    clips.forEach((clip, k) => {
      playbacks[k] = new Playback({
        button: buttons[k],
        clip,
        events,
        eventFields: fieldsOf(k),
        onState: onState(k),
        onEnded: () => {
          columns[k].classList.add('played');
          columns[k].classList.remove('unanswered');
          panel.unlock(names[k]);
          sayIdle();
        },
      });
    });
    // After a reload: what the server has already seen played keeps its slider open, with its draft value.
    slots.forEach((slot, k) => {
      if (slot.listened === true) {
        columns[k].classList.add('played');
        panel.restore(slot.slot, slot.value);
      }
    });
    loading.hidden = true;
    state.loaded = true;
    for (const playback of playbacks) playback.ready();
    sayIdle();
    dirty = true;
    prefetch(config.prefetch);
  };
  requestAnimationFrame(tick);
  load().catch(loadFailed(events, sayFailed, pageFields));
}

startPage(runSliders);
