// A demo's files (admins): what storage holds for it — the original as uploaded and everything the
// pipeline derived — each downloadable; the original video under the name it was uploaded with.
import { api, el } from "./lib/api";
import { $, fmtBytes } from "./lib/ml";

interface StoredFile { path: string; size: number; url: string; }
interface DemoFiles { demo_id: number; filename: string; total_bytes: number; files: StoredFile[]; }

// a folder with more files than this (frames) is listed folded
const FOLD = 12;

function fileRow(f: StoredFile, name = f.path): HTMLLIElement {
  return el("li", { "data-path": f.path }, el("a", { href: f.url, download: "" }, name), el("span", { class: "muted" }, ` ${fmtBytes(f.size)}`));
}

function folderOf(path: string): string {
  const i = path.lastIndexOf("/");
  return i < 0 ? "" : path.slice(0, i);
}

function render(d: DemoFiles): void {
  $("listing").hidden = false;
  $("files-title").textContent = `Demo ${d.demo_id}${d.filename ? ` · ${d.filename}` : ""}`;
  const original = d.files.find((f) => f.path.startsWith("original/"));
  const link = $("original") as HTMLAnchorElement;
  link.hidden = !original;
  if (original) { link.href = original.url; link.textContent = `Download the original video (${fmtBytes(original.size)})`; }
  const derived = d.files.filter((f) => f.path.startsWith("derived/")).length;
  $("files-summary").textContent = `${d.files.length} file${d.files.length === 1 ? "" : "s"}, ${fmtBytes(d.total_bytes)}: ` +
    (original ? "the original as uploaded" : "no original (rejected at upload or not stored)") +
    `, ${derived} derived by the pipeline.`;
  const folders = new Map<string, StoredFile[]>();
  for (const f of d.files) {
    const k = folderOf(f.path);
    folders.set(k, [...(folders.get(k) ?? []), f]);
  }
  const out: HTMLElement[] = [];
  for (const [folder, files] of folders) {
    const list = el("ul", { class: "files" }, ...files.map((f) => fileRow(f, f.path.slice(folder.length + 1))));
    const bytes = files.reduce((s, f) => s + f.size, 0);
    const title = `${folder}/ · ${files.length} file${files.length === 1 ? "" : "s"}, ${fmtBytes(bytes)}`;
    if (files.length > FOLD) out.push(el("details", { class: "folder", "data-folder": folder }, el("summary", {}, title), list));
    else out.push(el("section", { class: "folder", "data-folder": folder }, el("h3", {}, title), list));
  }
  if (!d.files.length) out.push(el("p", {}, "Storage holds no file for this demo."));
  $("files").replaceChildren(...out);
}

async function show(demo: number): Promise<void> {
  const msg = $("files-msg");
  if (!Number.isInteger(demo) || demo < 1) {
    msg.textContent = "A demo number is a whole number from 1 (the # in the review list).";
    msg.className = "error";
    $("listing").hidden = true;
    return;
  }
  ($("demo") as HTMLInputElement).value = String(demo);
  history.replaceState(null, "", `?demo=${demo}`);
  try {
    render(await api<DemoFiles>(`/demos/${demo}/files`));
    msg.textContent = "";
  } catch (e) {
    msg.textContent = (e as Error).message;
    msg.className = "error";
    $("listing").hidden = true;
  }
}

$("pick").addEventListener("submit", (ev) => {
  ev.preventDefault();
  show(Number(($("demo") as HTMLInputElement).value));
});
const start = new URLSearchParams(location.search).get("demo");
if (start) show(Number(start));
