// The header every page shares: the pages of the user's role, who is logged in, and logout.
// Pages include dist/header.js (web/src/header.ts), which fills the page's <header>; the start
// page calls renderHeader itself, since it logs people in and out without reloading.
import { api, User } from "./api";

export type Role = User["role"];
export const RANK: Record<Role, number> = { demonstrator: 0, annotator: 1, admin: 2 };

export interface SitePage { href: string; title: string; what: string; role: Role }

// the pages of each role, in the order people use them (the start page lists them with `what`)
export const PAGES: SitePage[] = [
  { href: "/upload.html", title: "Upload", what: "record or pick a video of a demonstration", role: "demonstrator" },
  { href: "/devices.html", title: "Devices", what: "recording devices: tool masks and camera calibrations", role: "demonstrator" },
  { href: "/review.html", title: "Review", what: "accept or discard reconstructed demonstrations", role: "annotator" },
  { href: "/label.html", title: "Label", what: "fingertips on frames, for the finger detector", role: "annotator" },
  { href: "/datasets.html", title: "Datasets", what: "freeze accepted demos into a dataset", role: "admin" },
  { href: "/policies.html", title: "Policies", what: "train, compare and accept policies", role: "admin" },
  { href: "/robots.html", title: "Robots", what: "arm, deploy, watch and stop robots", role: "admin" },
  { href: "/results.html", title: "Results", what: "closed-loop success of every deployment beside its offline error", role: "admin" },
  { href: "/jobs.html", title: "Jobs", what: "every job on the workers: progress, logs, cancel", role: "admin" },
  { href: "/users.html", title: "Users", what: "accounts, roles, passwords and tokens", role: "admin" },
  { href: "/files.html", title: "Files", what: "a demo's stored files and its original video", role: "admin" },
];

export function pagesFor(role: Role): SitePage[] {
  return PAGES.filter((p) => RANK[role] >= RANK[p.role]);
}

// pages reached from another one count as it in the navigation (a demo's page is part of Review)
const SECTION: Record<string, string> = { "/demo.html": "/review.html" };

function link(p: SitePage, here: string): HTMLAnchorElement {
  const a = document.createElement("a");
  a.href = p.href;
  a.textContent = p.title;
  a.title = p.what;
  if (p.href === here) a.setAttribute("aria-current", "page");
  return a;
}

/** Fill the page's <header>: brand, the role's pages, who is logged in and a logout button.
 * Anything page-specific already in the header (the label page's goal bar) stays where it is;
 * an element with id "who" is reused, so page scripts that write to it keep working. */
export function renderHeader(me: User | null, header: HTMLElement | null = document.querySelector("body > header")): void {
  if (!header) return;
  header.classList.add("site-header");
  let brand = header.querySelector<HTMLElement>(".brand");
  if (!brand) {
    brand = document.createElement("a");
    brand.className = "brand";
    header.prepend(brand);
  }
  if (brand instanceof HTMLAnchorElement) brand.href = "/";
  brand.textContent = "DemoAT";
  header.querySelectorAll(":scope > nav, :scope > .account").forEach((n) => n.remove());
  if (!me) return;
  const here = SECTION[location.pathname] ?? location.pathname;
  const nav = document.createElement("nav");
  nav.className = "site-nav";
  nav.setAttribute("aria-label", "Pages");
  nav.append(...pagesFor(me.role).map((p) => link(p, here)));
  brand.after(nav);

  const account = document.createElement("span");
  account.className = "account";
  const who = document.getElementById("who") ?? document.createElement("span");
  who.id = "who";
  who.textContent = `${me.username} (${me.role})`;
  const out = document.createElement("button");
  out.type = "button";
  out.className = "logout";
  out.textContent = "Log out";
  out.addEventListener("click", async () => {
    out.disabled = true;
    try { await api("/auth/logout", { method: "POST" }); } catch { /* the session is gone either way */ }
    location.href = "/";
  });
  account.append(who, out);
  header.append(account);
}
