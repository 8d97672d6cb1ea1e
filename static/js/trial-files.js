// The trial's four files, fetched the moment the page has been parsed: loaded by templates/trial.html as an
// async module right after #trial-config, so it runs before three.js and the player have arrived, and fills the
// progress bar over the stage while the files come in. trial.js imports `trialFiles` from here (one module
// instance per page, so the same fetches) once it runs.
import { fetchAll } from './player/loading.js';

/** The loading indicator over the stage: a bar with the share of the trial's bytes that have arrived. */
function showProgress(receivedBytes, totalBytes) {
  const bar = document.getElementById('load-progress');
  const percent = document.getElementById('load-percent');
  if (totalBytes === null || totalBytes === 0) {
    bar.removeAttribute('value'); // indeterminate until every file has said how long it is
    percent.textContent = '';
    return;
  }
  const share = Math.min(receivedBytes / totalBytes, 1);
  bar.value = share;
  percent.textContent = `${Math.floor(share * 100)} %`;
}

function start() {
  const config = JSON.parse(document.getElementById('trial-config').textContent);
  const files = [
    { url: config.audio_url, source: 'audio' },
    ...config.motion_urls.map((url, k) => ({ url, source: `motion ${k + 1}` })),
  ];
  return fetchAll(files, showProgress);
}

/** [audio bytes, ...motion bytes] of this page's trial; rejects naming the file that failed. */
export const trialFiles = start();
// trial.js reports a failure; until it has taken the promise, this keeps it from counting as unhandled.
trialFiles.catch(() => {});
