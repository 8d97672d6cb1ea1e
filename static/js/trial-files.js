// A page's stimulus files, fetched the moment the page has been parsed: loaded by the page's template as an async
// module right after #trial-config, so it runs before three.js and the player have arrived, and fills the
// progress bar over the stage while the files come in. The page's script (trial.js, sliders.js) imports
// `trialFiles` from here (one module instance per page, so the same fetches) once it runs.
import { fetchAll, pageFiles } from './player/loading.js';

/** The loading indicator over the stage: a bar with the share of the page's bytes that have arrived. */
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

async function start() {
  const config = JSON.parse(document.getElementById('trial-config').textContent);
  const files = pageFiles(config);
  const fetched = await fetchAll(files, showProgress);
  return files.map((file, k) => ({ ...file, ...fetched[k] }));
}

/** This page's files, as pageFiles lists them, each with its `bytes` and `type`; rejects naming the one that failed. */
export const trialFiles = start();
// The page reports a failure; until it has taken the promise, this keeps it from counting as unhandled.
trialFiles.catch(() => {});
