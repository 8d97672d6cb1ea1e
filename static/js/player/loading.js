// A page's files, fetched at once with one progress figure for them all: the page's loading indicator shows it
// while the speech, the motions and the videos arrive (the stimulus files are sent uncompressed, with their
// length). `pageFiles` lists what a page's config asks for. No dependencies.

/**
 * The files of a page's config, in order (docs/study.md, "The trial pages"): a slider page's per slot
 * (`slots[k]`: its `video_url`, or its `motion_url` and `audio_url`), else a trial's `stimuli` (each a motion
 * or a video; the speech `audio_url` with motions, while videos carry their own) or today's `audio_url` and
 * `motion_urls`. Each is `{url, source, role, index}`: `role` is audio, motion or video, `index` its slot or
 * position.
 */
export function pageFiles(config) {
  const files = [];
  const add = (url, role, index, source) => {
    if (typeof url === 'string') files.push({ url, role, index, source });
  };
  if (Array.isArray(config.slots)) {
    config.slots.forEach((slot, k) => {
      // A motion plays with the slot's clip, or silently without one; a video with its own sound, or muted
      // beside the slot's clip when it has one.
      if (slot.kind === 'video') add(slot.video_url, 'video', k, `${slot.slot} video`);
      else add(slot.motion_url, 'motion', k, `${slot.slot} motion`);
      add(slot.audio_url, 'audio', k, `${slot.slot} audio`);
    });
  } else if (Array.isArray(config.stimuli)) {
    add(config.audio_url, 'audio', 0, 'audio'); // the one clock of every figure, motion or (muted) video
    config.stimuli.forEach((stimulus, k) => {
      add(stimulus.url, stimulus.kind, k, `${stimulus.position} ${stimulus.kind}`);
    });
  } else {
    add(config.audio_url, 'audio', 0, 'audio');
    (config.motion_urls ?? []).forEach((url, k) => add(url, 'motion', k, `motion ${k + 1}`));
  }
  return files;
}

/**
 * Fetch every `{url, source}` (credentials of the session), in order, each as `{bytes, type}` (an ArrayBuffer
 * and the response's Content-Type). `onProgress(receivedBytes, totalBytes)` runs as bytes arrive; totalBytes is
 * null while a response has not yet announced its length, or never does. Rejects with an Error naming the
 * source and the HTTP status.
 */
export function fetchAll(files, onProgress) {
  const received = files.map(() => 0);
  const totals = files.map(() => null);
  const report = () => {
    const total = totals.every((n) => n !== null) ? totals.reduce((sum, n) => sum + n, 0) : null;
    onProgress(
      received.reduce((sum, n) => sum + n, 0),
      total,
    );
  };
  return Promise.all(
    files.map(async ({ url, source }, k) => {
      const response = await fetch(url, { credentials: 'same-origin' });
      if (!response.ok) throw new Error(`${source}: HTTP ${response.status}`);
      const type = response.headers.get('Content-Type') ?? '';
      const length = Number.parseInt(response.headers.get('Content-Length') ?? '', 10);
      if (length >= 0) totals[k] = length;
      report();
      if (response.body === null) {
        const bytes = await response.arrayBuffer();
        received[k] = bytes.byteLength;
        report();
        return { bytes, type };
      }
      const reader = response.body.getReader();
      const chunks = [];
      for (;;) {
        const { done, value } = await reader.read();
        if (done) break;
        chunks.push(value);
        received[k] += value.byteLength;
        report();
      }
      const bytes = new Uint8Array(received[k]);
      let offset = 0;
      for (const chunk of chunks) {
        bytes.set(chunk, offset);
        offset += chunk.byteLength;
      }
      return { bytes: bytes.buffer, type };
    }),
  );
}

/** Fetch the next page's files with low priority: reading the bodies leaves them in the HTTP cache (the server
 * sends max-age), so the next page starts from the cache. A failure only costs that page a normal load. */
export function prefetch(next) {
  if (!next) return;
  const urls = Array.isArray(next.urls) ? next.urls : pageFiles(next).map((file) => file.url);
  for (const url of urls) {
    fetch(url, { credentials: 'same-origin', priority: 'low' })
      .then((response) => response.arrayBuffer())
      .catch(() => {});
  }
}
