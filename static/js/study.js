// Small page scripts beside the trial player: the window size for the consent form (and a warning on trial pages
// when the window shrinks below the minimum), the sound check's clip, and the end page's redirect (that page only
// exists once the server has stored the last answer).
"use strict";

// Keeps `warning` shown while the window is below the minimum size; `measured(width, height)` hears every size.
function watchWindowSize(warning, minWidth, minHeight, measured) {
  function update() {
    const width = window.innerWidth;
    const height = window.innerHeight;
    measured(width, height);
    const small = width < minWidth || height < minHeight;
    warning.hidden = !small;
    if (small) {
      warning.textContent = warning.dataset.text.replace("{width}", width).replace("{height}", height);
    }
  }
  update();
  window.addEventListener("resize", update);
  return update;
}

(function consentForm() {
  const form = document.getElementById("consent-form");
  if (!form) return;
  const warning = document.getElementById("screen-warning");
  const update = watchWindowSize(
    warning,
    Number(form.dataset.minWidth),
    Number(form.dataset.minHeight),
    (width, height) => {
      form.elements.screen_width.value = String(width);
      form.elements.screen_height.value = String(height);
    },
  );
  form.addEventListener("submit", update);
})();

(function trialScreenWarning() {
  const warning = document.getElementById("screen-warning");
  if (!warning || document.getElementById("consent-form")) return;
  watchWindowSize(warning, Number(warning.dataset.minWidth), Number(warning.dataset.minHeight), () => {});
})();

(function soundCheck() {
  const button = document.getElementById("sound-play");
  if (!button) return;
  const audio = new Audio();
  audio.preload = "auto";
  button.addEventListener("click", () => {
    // a fresh URL each time: the server may have chosen a new count after a wrong answer
    audio.src = button.dataset.src + "?t=" + Date.now();
    audio.play().catch(() => { button.focus(); });
  });
})();

(function endRedirect() {
  const el = document.getElementById("redirect");
  if (!el) return;
  window.setTimeout(() => { window.location.assign(el.dataset.href); }, 3000);
})();
