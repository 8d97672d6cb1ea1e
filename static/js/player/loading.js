// A trial's files, fetched at once with one progress figure for them all: the page's loading indicator shows
// it while the speech and the three motions arrive (the stimulus files are sent uncompressed, with their
// length). No dependencies.

/**
 * Fetch every `{url, source}` (credentials of the session) as an ArrayBuffer, in order.
 * `onProgress(receivedBytes, totalBytes)` runs as bytes arrive; totalBytes is null while a response has not yet
 * announced its length, or never does. Rejects with an Error naming the source and the HTTP status.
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
      const length = Number.parseInt(response.headers.get('Content-Length') ?? '', 10);
      if (length >= 0) totals[k] = length;
      report();
      if (response.body === null) {
        const bytes = await response.arrayBuffer();
        received[k] = bytes.byteLength;
        report();
        return bytes;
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
      return bytes.buffer;
    }),
  );
}
