// The shared header (web/src/lib/nav.ts) on a page: included by every page but the start page as
// <script type="module" src="/dist/header.js"></script>, beside the page's own script.
import { currentUser } from "./lib/api";
import { renderHeader } from "./lib/nav";

currentUser().then((me) => renderHeader(me));
