// The page's texts into its elements. A text of the config (`config.text[key]`) comes with its phrases where
// the language is written without spaces (`config.phrases[key]`, cut by BudouX on the server): they are joined
// with <wbr>, and the element's CSS (word-break: keep-all) breaks lines only there. A text from the server's
// reply is shown as it is. No dependencies.

export class Texts {
  constructor(text, phrases) {
    this.text = text;
    this.phrases = phrases ?? {};
  }

  /** Put the config's text `key` into `element`, breakable only between its phrases. */
  show(element, key) {
    const parts = this.phrases[key];
    if (!Array.isArray(parts) || parts.length < 2) {
      element.textContent = this.text[key];
      return;
    }
    const nodes = [];
    parts.forEach((part, k) => {
      if (k > 0) nodes.push(document.createElement('wbr'));
      nodes.push(document.createTextNode(part));
    });
    element.replaceChildren(...nodes);
  }

  /** Whether `element` shows the config's text `key` now. */
  shows(element, key) {
    return element.textContent === this.text[key];
  }
}
