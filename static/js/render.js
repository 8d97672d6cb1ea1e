// The offline renderer's side of the page templates/render.html: the participants' stage (player/stage.js) with
// one motion or a trial's three, posed at the times generator/render.py asks for, each frame read back as a PNG.
// Nothing here runs on a clock: every frame is drawn at the time it is given, so a video is the same however
// slow the machine. Exposes `window.renderPage` once the module has loaded.
import { parseMotion } from './player/bvh.js';
import { Stage } from './player/stage.js';

let stage = null;
const canvas = document.getElementById('stage');

async function fetchText(url, source) {
  const response = await fetch(url);
  if (!response.ok) throw new Error(`${source}: HTTP ${response.status}`);
  return response.text();
}

window.renderPage = {
  /**
   * Build the stage: `motions` [{url, source}] side by side on a canvas of width x height CSS pixels (the page
   * runs at a device pixel ratio of 1), drawn as `figure`. Returns each motion's {nFrames, fps, durationS}.
   */
  async load({ motions, width, height, figure }) {
    canvas.style.width = `${width}px`;
    canvas.style.height = `${height}px`;
    const texts = await Promise.all(motions.map((m) => fetchText(m.url, m.source)));
    const parsed = texts.map((text, k) => parseMotion(text, motions[k].source));
    stage = new Stage(canvas, parsed, { figure });
    stage.resize();
    return parsed.map(({ nFrames, fps, durationS }) => ({ nFrames, fps, durationS }));
  },

  /** Draw the stage at each time (seconds) and return the frames as base64 PNGs, in order. */
  frames(timesS) {
    return timesS.map((t) => {
      stage.setTime(t);
      stage.render();
      // Read in the same task as the drawing, before the browser may clear the drawing buffer.
      return canvas.toDataURL('image/png').slice('data:image/png;base64,'.length);
    });
  },
};
