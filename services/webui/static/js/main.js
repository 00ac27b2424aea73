// Dashboard boot: /api/config, vehicle list and switch, WebSocket /ws?vehicle=ID with
// reconnect and backoff, full and incremental state messages, commands.
//
// Test hooks (Playwright): ids and data-testid in index.html; the boat marker #boat with
// data-x/-y/-yaw; stochastic edges path.edge-stoch.edge-<id>.status-<letter> with
// data-status; window.asvMetrics.poseRenders (see renderPose).

import { getJson, HttpError, onReachability, sendCommand, setToken, getToken, setViewToken, url } from "./api.js";
import { isNum, makeProjection, radii } from "./geo.js";
import { MapView } from "./map.js";
import { DASH, Panel, indexPolicy } from "./panel.js";

const $ = (id) => document.getElementById(id);

const SECTIONS = [
  "origin", "pose", "vehicle", "executor", "global_path", "local_path", "depth", "obstacles",
  "map", "camera", "waterline", "control", "thrust", "truth",
];
const IMAGE_MIN_INTERVAL_MS = 1000; // camera and grid images: at most 1 Hz
const METRICS_KEEP = 2000;

window.asvMetrics = { poseRenders: [] };

const app = {
  config: null,
  vehicle: null,
  vehicles: [],
  st: emptyState(),
  policy: null, // indexPolicy(view)
  policyRev: null, // revision of the policy we have (null = not fetched)
  policyFetching: false,
  ws: null,
  wsGen: 0,
  statusInState: false, // state messages carry vehicle_status (else polled from /api/health)
  backoffMs: 500,
  reconnectTimer: null,
  everOpen: false,
  map: null,
  panel: new Panel(),
  cam: { rev: null, shownRev: null, last: 0, timer: null, loading: false },
  grid: { rev: null, shownRev: null, last: 0, timer: null },
  unreachable: false,
  wsDown: true,
};

function emptyState() {
  const st = { revision: 0, track: [], health: null, events: [], last_seq: 0 };
  for (const s of SECTIONS) st[s] = null;
  return st;
}

// ----------------------------------------------------------------- banner / connection

function renderBanner() {
  const b = $("banner");
  let text = null;
  if (app.unreachable) text = "webui unreachable, retrying";
  else if (app.wsDown && app.everOpen) text = "live updates lost, reconnecting";
  b.hidden = text === null;
  if (text !== null && b.textContent !== text) b.textContent = text;
}

function setConn(state, text) {
  const c = $("conn");
  c.className = `conn conn-${state}`;
  c.textContent = text;
  c.setAttribute("data-state", state);
}

onReachability((u) => {
  app.unreachable = u;
  renderBanner();
});

// ----------------------------------------------------------------- boot

async function boot() {
  const tok = $("token");
  tok.value = getToken();
  tok.addEventListener("input", () => setToken(tok.value.trim()));
  $("token-form").addEventListener("submit", (ev) => ev.preventDefault());
  wireCommands();
  $("vehicle").addEventListener("change", (ev) => switchVehicle(ev.target.value));
  window.addEventListener("resize", () => app.map && app.map.invalidate());
  setInterval(() => app.panel.renderHealth(), 1000);

  let delay = 500;
  let retryNow = null;
  tok.addEventListener("input", () => retryNow && retryNow());
  for (;;) {
    try {
      app.config = await getJson("/api/config");
      break;
    } catch (e) {
      if (e instanceof HttpError && e.status === 401) {
        setViewToken(true); // this webui wants the token for viewing too
        setConn("down", "token needed");
        showNote("this webui needs the operator token to show anything: enter it in the token field");
      } else {
        setConn("down", "no webui");
        if (e instanceof HttpError) showNote(`webui config: ${e.detail || e.message}`);
      }
      await new Promise((r) => {
        const t = setTimeout(r, delay);
        retryNow = () => {
          clearTimeout(t);
          r();
        };
      });
      retryNow = null;
      delay = Math.min(delay * 2, 5000);
    }
  }
  setViewToken(app.config.view_token);
  app.map = new MapView($("map"), app.config, url);
  if (!app.config.tiles) showNote("no base map (the webui has no --tiles)");
  app.panel.reset();
  app.panel.renderEvents();
  setVehicles(app.config.vehicles || []);
  pollVehicleStatus();
  const wanted = new URLSearchParams(location.search).get("vehicle");
  switchVehicle(wanted || app.config.vehicle || (app.vehicles[0] ?? null), true);
}

function showNote(text) {
  const n = $("map-note");
  n.hidden = !text;
  n.textContent = text || "";
}

function sleep(ms) {
  return new Promise((r) => setTimeout(r, ms));
}

// ----------------------------------------------------------------- vehicles

function vehicleId(v) {
  return typeof v === "string" ? v : v && typeof v.id === "string" ? v.id : null;
}

function setVehicles(list) {
  const ids = (Array.isArray(list) ? list : []).map(vehicleId).filter(Boolean);
  if (app.vehicle && !ids.includes(app.vehicle)) ids.push(app.vehicle);
  ids.sort();
  app.vehicles = ids;
  const sel = $("vehicle");
  const key = ids.join("\n");
  if (sel.dataset.key !== key) {
    sel.innerHTML = ids.length
      ? ids.map((id) => `<option value="${escAttr(id)}">${escAttr(id)}</option>`).join("")
      : `<option value="">${DASH}</option>`;
    sel.dataset.key = key;
  }
  if (app.vehicle) sel.value = app.vehicle;
}

function escAttr(s) {
  return String(s).replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
}

function switchVehicle(id, first = false) {
  if (!id) {
    setConn("down", "no vehicle");
    return;
  }
  if (id === app.vehicle && !first) return;
  app.vehicle = id;
  setVehicles(app.vehicles);
  const q = new URLSearchParams(location.search);
  q.set("vehicle", id);
  history.replaceState(null, "", `${location.pathname}?${q}`);
  // forget everything about the previous vehicle
  closeSocket();
  app.st = emptyState();
  app.policy = null;
  app.policyRev = null;
  app.cam = { rev: null, shownRev: null, last: 0, timer: null, loading: false };
  app.grid = { rev: null, shownRev: null, last: 0, timer: null };
  $("camera").hidden = true;
  $("camera").removeAttribute("src");
  $("camera-none").hidden = false;
  app.panel.reset();
  app.panel.renderEvents();
  answer("answer", null, DASH);
  app.map.reset();
  renderAll();
  app.backoffMs = 500;
  connect();
}

// ----------------------------------------------------------------- WebSocket

function closeSocket() {
  clearTimeout(app.reconnectTimer);
  app.reconnectTimer = null;
  app.wsGen += 1; // handlers of the old socket become no-ops
  if (app.ws) {
    try {
      app.ws.close();
    } catch {
      /* already closed */
    }
  }
  app.ws = null;
}

function scheduleReconnect() {
  clearTimeout(app.reconnectTimer);
  const jitter = Math.random() * 0.3 * app.backoffMs;
  const wait = app.backoffMs + jitter;
  app.backoffMs = Math.min(app.backoffMs * 2, 5000);
  setConn("down", `reconnecting in ${Math.ceil(wait / 1000)} s`);
  app.reconnectTimer = setTimeout(connect, wait);
}

/** Check the server over HTTP (state + gap events), then open the socket. */
async function connect() {
  const gen = ++app.wsGen;
  const vehicle = app.vehicle;
  setConn("connecting", "connecting…");
  try {
    const snap = await getJson("/api/state", { vehicle });
    if (gen !== app.wsGen) return;
    applyState({ ...snap, full: true }, false);
  } catch (e) {
    if (gen !== app.wsGen) return;
    if (e instanceof HttpError && e.status === 404) showNote(`vehicle ${vehicle}: ${e.detail || "unknown"}`);
    else if (e instanceof HttpError && e.status === 401) showNote("view token needed: enter the operator token");
    scheduleReconnect();
    return;
  }
  await fillEvents(gen);
  if (gen !== app.wsGen) return;
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  let ws;
  try {
    ws = new WebSocket(`${proto}//${location.host}${url("/ws", { vehicle })}`);
  } catch {
    scheduleReconnect();
    return;
  }
  app.ws = ws;
  ws.onopen = () => {
    if (gen !== app.wsGen) return;
    app.everOpen = true;
    app.wsDown = false;
    app.backoffMs = 500;
    setConn("live", "live");
    renderBanner();
  };
  ws.onmessage = (ev) => {
    if (gen !== app.wsGen) return;
    let msg;
    try {
      msg = JSON.parse(ev.data);
    } catch {
      return;
    }
    try {
      onMessage(msg);
    } catch (err) {
      console.error("dashboard: bad message", err);
    }
  };
  ws.onclose = () => {
    if (gen !== app.wsGen) return;
    app.wsDown = true;
    app.ws = null;
    renderBanner();
    scheduleReconnect();
  };
  ws.onerror = () => {
    /* onclose follows */
  };
}

/** GET /api/events?since=last_seq: events missed while disconnected. */
async function fillEvents(gen) {
  const since = app.panel.lastSeq;
  if (!since) return;
  try {
    const r = await getJson("/api/events", { vehicle: app.vehicle, since });
    if (gen === app.wsGen && r && Array.isArray(r.events)) app.panel.addEvents(r.events);
  } catch {
    /* the next reconnect tries again */
  }
}

function onMessage(msg) {
  if (!msg || typeof msg !== "object") return;
  if (msg.type === "vehicles") {
    setVehicles(msg.vehicles);
    return;
  }
  if (msg.type === "state") applyState(msg, true);
}

// ----------------------------------------------------------------- state

/** Merge a full or incremental state message and re-render what it touched. */
function applyState(msg, pushed) {
  const st = app.st;
  const changed = new Set();
  // The API doc adds `vehicle` (the id) to the snapshot, which has a `vehicle` section (the
  // vehicle/status) too: accept the id as a string and the section as an object, or under
  // `vehicle_status`.
  msg = { ...msg };
  if (typeof msg.vehicle === "string") {
    if (msg.vehicle !== app.vehicle) return; // a message for another vehicle
    delete msg.vehicle;
  }
  if ("vehicle_status" in msg) {
    msg.vehicle = msg.vehicle_status;
    app.statusInState = true;
  } else if (msg.full && msg.vehicle === undefined) {
    msg.vehicle = app.statusInState ? null : app.st.vehicle; // kept from /api/health
  }
  if (msg.full) {
    for (const s of SECTIONS) {
      const v = msg[s] === undefined ? null : msg[s];
      st[s] = v;
      changed.add(s);
    }
    st.track = Array.isArray(msg.track) ? msg.track : [];
    changed.add("track");
    st.health = msg.health || null;
    changed.add("health");
  } else {
    for (const s of SECTIONS) {
      if (s in msg) {
        st[s] = msg[s];
        changed.add(s);
      }
    }
    if (Array.isArray(msg.track)) {
      st.track = msg.track;
      changed.add("track");
    } else if (Array.isArray(msg.track_append) && msg.track_append.length) {
      st.track.push(...msg.track_append);
      if (st.track.length > 6000) st.track = st.track.slice(-5000);
      changed.add("track_append");
    }
    if ("health" in msg) {
      st.health = msg.health;
      changed.add("health");
    }
  }
  if (isNum(msg.revision)) st.revision = msg.revision;
  if (isNum(msg.now)) st.now = msg.now;

  // a restarted webui numbers its events from 1 again: forget ours
  if (msg.full && isNum(msg.last_seq) && msg.last_seq < app.panel.lastSeq) app.panel.clearEvents();
  if (Array.isArray(msg.events) && msg.events.length) {
    const first = Math.min(...msg.events.map((e) => (isNum(e.seq) ? e.seq : Infinity)));
    const gap = app.panel.lastSeq > 0 && first > app.panel.lastSeq + 1;
    if (gap) fillEvents(app.wsGen);
    if (app.panel.addEvents(msg.events)) changed.add("events");
  }

  // the policy: refetch when its revision changes
  if ("policy_revision" in msg && msg.policy_revision !== app.policyRev) fetchPolicy(msg.policy_revision);

  render(changed, msg.track_append, pushed);
}

async function fetchPolicy(rev) {
  if (app.policyFetching) {
    app.policyWanted = rev;
    return;
  }
  const vehicle = app.vehicle;
  app.policyFetching = true;
  try {
    if (!rev) {
      app.policy = null;
      app.policyRev = rev ?? 0;
    } else {
      try {
        const view = await getJson("/api/policy", { vehicle });
        if (vehicle !== app.vehicle) return;
        app.policy = indexPolicy(view);
        app.policyRev = isNum(view.policy_revision) ? view.policy_revision : rev;
      } catch (e) {
        if (vehicle !== app.vehicle) return;
        if (e instanceof HttpError && e.status === 404) {
          app.policy = null;
          app.policyRev = rev;
        } else {
          return; // network: try again with the next message
        }
      }
    }
    app.map.setPolicy(app.policy ? app.policy.view : null);
    updateProjection();
    render(new Set(["executor", "policy"]), null, false);
  } finally {
    app.policyFetching = false;
    if (app.policyWanted !== undefined && app.policyWanted !== app.policyRev) {
      const w = app.policyWanted;
      app.policyWanted = undefined;
      fetchPolicy(w);
    } else {
      app.policyWanted = undefined;
    }
  }
}

/** The ENU origin: mission/origin, else the policy's graph origin, else derived from the
 * pose's own lat/lon and x/y. */
function currentOrigin() {
  const st = app.st;
  if (st.origin && isNum(st.origin.lat0) && isNum(st.origin.lon0)) return { lat0: st.origin.lat0, lon0: st.origin.lon0 };
  const po = app.policy && app.policy.view.origin;
  if (po && isNum(po.lat0) && isNum(po.lon0)) return { lat0: po.lat0, lon0: po.lon0 };
  const p = st.pose;
  if (p && p.fix_ok && isNum(p.lat) && isNum(p.lon) && isNum(p.x) && isNum(p.y) && (p.lat !== 0 || p.lon !== 0)) {
    const r = radii(p.lat);
    return { lat0: p.lat - (p.y / r.m) * (180 / Math.PI), lon0: p.lon - (p.x / r.nCos) * (180 / Math.PI) };
  }
  return null;
}

/** The map's projection: the mission origin, or (until one is known) a stand-in origin at
 * 0°, 0° so that the geometry still shows at the right scale, relative to each other. */
function updateProjection() {
  const o = currentOrigin();
  const proj = makeProjection(o || { lat0: 0, lon0: 0 });
  proj.fallback = !o;
  app.map.setProjection(proj);
  const note = $("map-note");
  if (!o) {
    showNote("no mission origin yet: positions are relative, not on the base map");
  } else if (note.textContent.startsWith("no mission origin")) {
    showNote(app.config && !app.config.tiles ? "no base map (the webui has no --tiles)" : "");
  }
}

function renderAll() {
  render(new Set([...SECTIONS, "track", "health", "events", "policy"]), null, false);
}

function render(changed, trackAppend, pushed) {
  const st = app.st;
  const map = app.map;
  const ix = app.policy;
  if (changed.has("origin") || changed.has("pose") || changed.has("policy")) updateProjection();
  if (changed.has("track")) map.setTrack(st.track);
  else if (changed.has("track_append") && trackAppend) map.appendTrack(trackAppend);
  if (changed.has("pose")) renderPose(pushed);
  if (changed.has("global_path")) map.setGlobalPath(st.global_path);
  if (changed.has("local_path")) map.setLocalPath(st.local_path);
  if (changed.has("executor") || changed.has("policy")) {
    const ex = st.executor;
    if (ex) {
      map.setEdgeStatuses(ex.edges);
      map.setVisited(ex.visited);
    }
    app.panel.renderTree(ix, ex ? ex.policy_node : null);
    app.panel.renderSkip(ix, ex ? ex.visited : []);
  }
  if (changed.has("executor") || changed.has("global_path") || changed.has("policy")) {
    const gp = st.global_path;
    const ex = st.executor;
    map.setActiveEdge(ex && ex.phase === "attempting" && gp && isNum(gp.edge_id) ? gp.edge_id : -1);
  }
  if (changed.has("executor") || changed.has("global_path") || changed.has("policy") || changed.has("events")) {
    app.panel.renderAction(st, ix);
  }
  if (changed.has("vehicle") || changed.has("depth")) app.panel.renderVehicle(st);
  if (changed.has("health")) app.panel.setHealth(st.health);
  if (changed.has("map")) updateGrid();
  if (changed.has("camera")) updateCamera();
}

/** When state messages do not carry the vehicle/status section (their `vehicle` is the
 * id), read it from /api/health (`vehicle_status`) every 2 s instead. */
async function pollVehicleStatus() {
  for (;;) {
    await sleep(2000);
    if (app.statusInState || !app.vehicle || app.wsDown) continue;
    const vehicle = app.vehicle;
    try {
      const h = await getJson("/api/health", { vehicle });
      if (vehicle !== app.vehicle || app.statusInState) continue;
      app.st.vehicle = h.vehicle_status || null;
      if (h.depth !== undefined) app.st.depth = h.depth;
      app.panel.renderVehicle(app.st);
    } catch {
      /* the banner shows it; try again */
    }
  }
}

function renderPose(pushed) {
  const pose = app.st.pose;
  const el = app.map.setPose(pose);
  app.panel.renderPose(app.st);
  if (pushed && el && pose) {
    const rec = { stamp: pose.stamp, x: pose.x, y: pose.y };
    requestAnimationFrame(() => {
      const m = window.asvMetrics.poseRenders;
      m.push({ ...rec, t_ms: performance.timeOrigin + performance.now() });
      if (m.length > METRICS_KEEP) m.splice(0, m.length - METRICS_KEEP);
    });
  }
}

// ----------------------------------------------------------------- images (≤ 1 Hz)

function updateGrid() {
  const sec = app.st.map;
  if (!sec) {
    app.map.clearGrid();
    app.grid.shownRev = null;
    return;
  }
  app.grid.rev = sec.revision;
  const g = app.grid;
  const due = g.last + IMAGE_MIN_INTERVAL_MS - performance.now();
  if (due > 0) {
    if (!g.timer) g.timer = setTimeout(() => { g.timer = null; updateGrid(); }, due);
    return;
  }
  if (g.shownRev === g.rev) return;
  g.last = performance.now();
  g.shownRev = g.rev;
  app.map.setGrid(sec, url("/api/grid.png", { vehicle: app.vehicle, rev: sec.revision }));
}

function updateCamera() {
  const sec = app.st.camera;
  const img = $("camera");
  if (!sec) {
    img.hidden = true;
    $("camera-none").hidden = false;
    return;
  }
  const c = app.cam;
  c.rev = sec.revision;
  const due = c.last + IMAGE_MIN_INTERVAL_MS - performance.now();
  if (due > 0 || c.loading) {
    if (!c.timer) c.timer = setTimeout(() => { c.timer = null; updateCamera(); }, Math.max(due, 100));
    return;
  }
  if (c.shownRev === c.rev) return;
  c.last = performance.now();
  c.shownRev = c.rev;
  c.loading = true;
  const vehicle = app.vehicle;
  const pre = new Image();
  pre.onload = () => {
    c.loading = false;
    if (vehicle !== app.vehicle) return;
    img.src = pre.src;
    img.hidden = false;
    img.setAttribute("data-rev", String(sec.revision));
    $("camera-none").hidden = true;
  };
  pre.onerror = () => {
    c.loading = false;
  };
  pre.src = url("/api/camera.jpg", { vehicle, rev: sec.revision });
}

// ----------------------------------------------------------------- commands

function wireCommands() {
  const cmd = (id, label, body, confirmText) => {
    $(id).addEventListener("click", async () => {
      const b = typeof body === "function" ? body() : body;
      if (!b) return;
      if (confirmText && !window.confirm(confirmText)) {
        answer(label, null, "cancelled");
        return;
      }
      const btn = $(id);
      btn.disabled = true;
      answer(label, null, "sending…");
      try {
        const r = await sendCommand({ vehicle: app.vehicle, ...b });
        answer(label, r.ok, r.text);
      } finally {
        btn.disabled = false;
        app.panel.renderAction(app.st, app.policy); // force buttons back to the phase's state
        app.panel.renderSkip(app.policy, app.st.executor ? app.st.executor.visited : []);
      }
    });
  };
  cmd("cmd-pause", "pause", { target: "executor", op: "pause" });
  cmd("cmd-resume", "resume", { target: "executor", op: "resume" });
  cmd("cmd-abort", "abort", { target: "executor", op: "abort" }, "Abort the mission? The boat returns to the start.");
  cmd("cmd-skip", "skip", () => {
    const v = $("skip-target").value;
    if (v === "") {
      answer("skip", false, "no target selected");
      return null;
    }
    return { target: "executor", op: "skip", target_id: Number(v) };
  });
  cmd("cmd-force-t", "force T", { target: "executor", op: "force", outcome: "T" });
  cmd("cmd-force-u", "force U", { target: "executor", op: "force", outcome: "U" });
  cmd("cmd-hold", "hold", { target: "vehicle", op: "mode", mode: "HOLD" });
  cmd("cmd-arm", "arm", { target: "vehicle", op: "arm" });
  cmd("cmd-disarm", "disarm", { target: "vehicle", op: "disarm" }, "Disarm the vehicle? The thrusters stop.");
}

function answer(label, ok, text) {
  $("cmd-op").textContent = `${label}:`;
  const a = $("cmd-answer");
  a.textContent = text;
  a.className = `answer ${ok === true ? "ok" : ok === false ? "err" : "pending"}`;
  a.setAttribute("data-ok", ok === true ? "1" : ok === false ? "0" : "");
}

boot().catch((e) => console.error("dashboard boot failed", e));
