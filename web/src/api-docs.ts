// /api/docs: Swagger UI from this server (web/static/dist/swagger, copied from the swagger-ui-dist
// package at build time), never a CDN; its "Try it out" requests carry the CSRF header that
// state-changing calls with the session cookie need.
import { CSRF } from "./lib/api";

interface SwaggerRequest { headers: Record<string, string> }
declare const SwaggerUIBundle: (options: Record<string, unknown>) => unknown;

SwaggerUIBundle({
  url: "/api/openapi.json",
  dom_id: "#swagger-ui",
  deepLinking: true,
  requestInterceptor: (req: SwaggerRequest) => { Object.assign(req.headers, CSRF); return req; },
});
