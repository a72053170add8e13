// One key map for the pages that step through frames (the demo page and the label page), and the
// `?` overlay that lists it. Keys that mean something on both pages mean the same thing on both:
// ←/→ always move one frame, N always goes to the next item of the queue, U always undoes, ? always
// shows the keys. A letter never changes meaning between pages (A/D are accept/discard on the demo
// page and nothing on the label page; frames are the arrows everywhere).

export interface KeyDoc { keys: string; what: string; }

export const KEYS = {
  prevFrame: "ArrowLeft",
  nextFrame: "ArrowRight",
  next: "n",
  undo: "u",
  help: "?",
} as const;

export const SHARED_KEYS: KeyDoc[] = [
  { keys: "← / →", what: "previous / next frame" },
  { keys: "N", what: "next in the queue (the next demo to review · the next frame to label)" },
  { keys: "U", what: "undo" },
  { keys: "?", what: "show or hide this list of keys (Esc closes it)" },
];

export const DEMO_KEYS: KeyDoc[] = [
  { keys: "Shift + ← / →", what: "previous / next flagged frame" },
  { keys: "Space", what: "play / pause" },
  { keys: "A", what: "accept the demo" },
  { keys: "D", what: "discard: pick a reason in the list first (D never picks one for you)" },
  { keys: "Enter", what: "in the reason list: discard with the reason picked" },
];

export const LABEL_KEYS: KeyDoc[] = [
  { keys: "click", what: "place the active tip (then the other one)" },
  { keys: "1 / 2", what: "make left / right the active tip" },
  { keys: "V", what: "cycle the active tip: visible → occluded → out of frame" },
  { keys: "G · O · C", what: "gripper: toggle · open · closed" },
  { keys: "S", what: "save" },
  { keys: "Enter", what: "save and go to the next frame to label" },
  { keys: "Z · Ctrl+Z", what: "undo (as U)" },
  { keys: "wheel · + − 0", what: "zoom at the cursor · reset the zoom" },
  { keys: "drag · Space+drag", what: "pan" },
];

/** Key presses meant for a text field, not for the page. */
export function typing(t: EventTarget | null): boolean {
  return t instanceof HTMLTextAreaElement
    || (t instanceof HTMLInputElement && t.type !== "range" && t.type !== "checkbox" && t.type !== "button")
    || (t instanceof HTMLElement && t.isContentEditable);
}

/** The page's key for a letter, whatever the case. */
export function is(e: KeyboardEvent, key: string): boolean {
  return e.key.length === 1 ? e.key.toLowerCase() === key : e.key === key;
}

function dl(docs: KeyDoc[]): HTMLDListElement {
  const d = document.createElement("dl");
  d.className = "keys";
  for (const k of docs) {
    const dt = document.createElement("dt"), dd = document.createElement("dd");
    dt.textContent = k.keys; dd.textContent = k.what;
    d.append(dt, dd);
  }
  return d;
}

let overlay: HTMLElement | null = null;

export function helpOpen(): boolean { return !!overlay && !overlay.hidden; }

export function toggleHelp(show = !helpOpen()): void {
  if (!overlay) return;
  overlay.hidden = !show;
  document.body.dataset.keysHelp = show ? "open" : "";
  if (show) overlay.querySelector<HTMLButtonElement>("button")?.focus();
}

/**
 * The `?` overlay: the keys every page shares, then this page's own. While it is open, it takes
 * every key press (Esc or ? closes it), so nothing happens on the page behind it.
 */
export function installKeyHelp(page: string, own: KeyDoc[]): void {
  overlay = document.createElement("div");
  overlay.id = "keys-help";
  overlay.className = "keys-help";
  overlay.hidden = true;
  overlay.setAttribute("role", "dialog");
  overlay.setAttribute("aria-label", "keyboard keys");
  const box = document.createElement("div");
  box.className = "keys-help-box";
  const h = document.createElement("h2");
  h.textContent = "Keys";
  const close = document.createElement("button");
  close.type = "button";
  close.className = "secondary keys-help-close";
  close.textContent = "Close (Esc)";
  close.addEventListener("click", () => toggleHelp(false));
  const h3a = document.createElement("h3"), h3b = document.createElement("h3");
  h3a.textContent = "On every page"; h3b.textContent = `On the ${page}`;
  box.append(h, dl(SHARED_KEYS), h3b, dl(own), close);
  box.insertBefore(h3a, box.children[1]);
  overlay.append(box);
  overlay.addEventListener("click", (e) => { if (e.target === overlay) toggleHelp(false); });
  document.body.append(overlay);

  window.addEventListener("keydown", (e) => {
    if (typing(e.target)) return;
    if (e.key === KEYS.help) { e.preventDefault(); e.stopImmediatePropagation(); toggleHelp(); return; }
    if (!helpOpen()) return;
    if (e.key === "Escape") toggleHelp(false);
    if (e.key !== "Tab" && !(e.key === "Enter" && e.target instanceof HTMLButtonElement)) e.preventDefault();
    e.stopImmediatePropagation();
  }, true);
}

/** A small "? keys" button for the page's header or panel. */
export function helpButton(): HTMLButtonElement {
  const b = document.createElement("button");
  b.type = "button";
  b.id = "keys-button";
  b.className = "secondary keys-button";
  b.title = "keys (?)";
  b.textContent = "? keys";
  b.addEventListener("click", () => toggleHelp());
  return b;
}
