// Fetch helpers for the webui API (docs/webui-api.md) and the operator token.
//
// The operator token lives in sessionStorage (this tab only, gone when it closes), never
// in a cookie; it is sent as the X-ASV-Token header on POST /api/command, and (when the
// server's view_token is on) on every GET and as ?token= on image / WebSocket URLs.

const TOKEN_KEY = "asv-operator-token";

let viewToken = false;
const listeners = new Set();
let unreachable = false;

export function setViewToken(on) {
  viewToken = !!on;
}

export function getToken() {
  try {
    return sessionStorage.getItem(TOKEN_KEY) || "";
  } catch {
    return "";
  }
}

export function setToken(t) {
  try {
    if (t) sessionStorage.setItem(TOKEN_KEY, t);
    else sessionStorage.removeItem(TOKEN_KEY);
  } catch {
    /* storage disabled: the token is only in the input field */
  }
}

/** Subscribe to reachability changes: fn(unreachable: boolean). */
export function onReachability(fn) {
  listeners.add(fn);
}

export function setUnreachable(u) {
  if (u === unreachable) return;
  unreachable = u;
  for (const fn of listeners) fn(u);
}

/** An HTTP error with the server's JSON detail when there is one. */
export class HttpError extends Error {
  constructor(status, detail) {
    super(`HTTP ${status}${detail ? ": " + detail : ""}`);
    this.status = status;
    this.detail = detail;
  }
}

/** A URL with query parameters (null/undefined values left out), plus ?token= when the
 * server wants the token for viewing. */
export function url(path, params = {}) {
  const q = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) {
    if (v !== null && v !== undefined && v !== "") q.set(k, String(v));
  }
  if (viewToken && getToken()) q.set("token", getToken());
  const s = q.toString();
  return s ? `${path}?${s}` : path;
}

function headers(path, extra = {}) {
  const h = { Accept: "application/json", ...extra };
  const t = getToken();
  // /api/config tells whether viewing needs the token: it gets the token when we have one
  if (t && (viewToken || path === "/api/config")) h["X-ASV-Token"] = t;
  return h;
}

async function detailOf(resp) {
  try {
    const j = await resp.json();
    if (j && typeof j.detail === "string") return j.detail;
    if (j && j.detail !== undefined) return JSON.stringify(j.detail);
  } catch {
    /* not JSON */
  }
  return resp.statusText || "";
}

/** GET JSON. A network failure marks the webui unreachable and throws; an HTTP error
 * (the server answered) throws HttpError and marks it reachable. */
export async function getJson(path, params = {}, { timeoutMs = 8000 } = {}) {
  const ctl = new AbortController();
  const timer = setTimeout(() => ctl.abort(), timeoutMs);
  let resp;
  try {
    resp = await fetch(url(path, params), { headers: headers(path), signal: ctl.signal, cache: "no-store" });
  } catch (e) {
    setUnreachable(true);
    throw e;
  } finally {
    clearTimeout(timer);
  }
  setUnreachable(false);
  if (!resp.ok) throw new HttpError(resp.status, await detailOf(resp));
  return resp.json();
}

/** POST /api/command; resolves to the text to show the operator ("ok" or the reason). */
export async function sendCommand(body) {
  const token = getToken();
  let resp;
  try {
    resp = await fetch("/api/command", {
      method: "POST",
      headers: { "Content-Type": "application/json", Accept: "application/json", "X-ASV-Token": token },
      body: JSON.stringify(body),
      cache: "no-store",
    });
  } catch {
    setUnreachable(true);
    return { ok: false, text: "not sent: webui unreachable" };
  }
  setUnreachable(false);
  if (resp.status === 401) return { ok: false, text: "refused: operator token missing or wrong" };
  if (!resp.ok) return { ok: false, text: `refused (${resp.status}): ${await detailOf(resp)}` };
  let j = null;
  try {
    j = await resp.json();
  } catch {
    return { ok: false, text: "bad answer from the webui" };
  }
  if (j && j.ok) return { ok: true, text: "ok" };
  return { ok: false, text: (j && j.error) || "refused (no reason given)" };
}
