// The side panel: action in words, expected remaining distance, policy tree, vehicle,
// health table, event log, skip-target select. Pure DOM; every missing value is "—".

import { isNum } from "./geo.js";

export const DASH = "—";
const $ = (id) => document.getElementById(id);

export function esc(s) {
  return String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}

function setText(id, text) {
  const el = $(id);
  if (el && el.textContent !== text) el.textContent = text;
}

export function fmtDist(m) {
  if (!isNum(m)) return DASH;
  if (Math.abs(m) >= 1000) return `${(m / 1000).toFixed(2)} km`;
  return `${Math.round(m)} m`;
}

export function fmtAge(s) {
  if (!isNum(s)) return DASH;
  if (s < 10) return `${s.toFixed(1)} s`;
  if (s < 120) return `${Math.round(s)} s`;
  if (s < 7200) return `${Math.round(s / 60)} min`;
  return `${Math.round(s / 3600)} h`;
}

/** An event or clock stamp (clock seconds: Unix time at time scale 1) as HH:MM:SS. */
export function fmtTime(stamp) {
  if (!isNum(stamp)) return DASH;
  if (stamp > 1e9) {
    const d = new Date(stamp * 1000);
    return d.toLocaleTimeString([], { hour: "2-digit", minute: "2-digit", second: "2-digit", hour12: false });
  }
  return `t=${stamp.toFixed(1)} s`;
}

// ----------------------------------------------------------------- policy helpers

/** Index a policy view: node names, tree by id, root, parents, cost-to-go per node. */
export function indexPolicy(view) {
  if (!view) return null;
  const names = new Map();
  for (const n of view.nodes || []) names.set(n.id, n.name || `node ${n.id}`);
  const edges = new Map();
  for (const e of view.stochastic_edges || []) edges.set(e.id, e);
  const tree = new Map();
  const parents = new Map();
  for (const t of view.tree || []) {
    tree.set(t.id, t);
    for (const c of t.children || []) {
      if (!parents.has(c)) parents.set(c, []);
      parents.get(c).push(t.id);
    }
  }
  let root = null;
  for (const id of tree.keys()) {
    if (!parents.has(id) && (root === null || id < root)) root = id;
  }
  // Expected cost-to-go (m) of every node, as the solver defines it: an OR node costs its
  // action plus its next node; an AND node (attempt of stochastic edge e) costs
  // p_open (length + open branch) + p_blocked (blocked cost + blocked branch).
  const ctg = new Map();
  const visit = (id, depth) => {
    if (ctg.has(id)) return ctg.get(id);
    const t = tree.get(id);
    if (!t || depth > 10000) return NaN;
    let v = NaN;
    if (isNum(t.expected_cost)) v = t.expected_cost;
    else if (t.kind === "or") {
      const c = t.action && isNum(t.action.cost) ? t.action.cost : NaN;
      const next = (t.children || [])[0];
      v = c + (next === undefined ? 0 : visit(next, depth + 1));
    } else if (t.kind === "and") {
      const e = edges.get(t.edge_id);
      const [open, blocked] = t.children || [];
      if (e && isNum(e.p_block) && isNum(e.length)) {
        const bc = isNum(e.blocked_cost) ? e.blocked_cost : isNum(e.cost_blocked) ? e.cost_blocked : e.length;
        v = (1 - e.p_block) * (e.length + visit(open, depth + 1)) + e.p_block * (bc + visit(blocked, depth + 1));
      }
    }
    ctg.set(id, v);
    return v;
  };
  for (const id of tree.keys()) visit(id, 0);
  return { view, names, edges, tree, parents, root, ctg };
}

function nodeName(ix, id) {
  if (!isNum(id)) return DASH;
  return (ix && ix.names.get(id)) || `node ${id}`;
}

function isStartNode(ix, id) {
  return !!(ix && (ix.view.nodes || []).find((n) => n.id === id && n.start));
}

function edgeLabel(ix, eid) {
  const e = ix && ix.edges.get(eid);
  return e && e.kind ? `edge ${eid} (${e.kind})` : `edge ${eid}`;
}

/** The tree entry of the executor's current node (policy_node is a string id). */
export function currentEntry(ix, policyNode) {
  if (!ix || policyNode === null || policyNode === undefined) return null;
  const id = Number(policyNode);
  return Number.isInteger(id) ? ix.tree.get(id) || null : null;
}

/** True when the newest pause/resume/abort/done/start event is a pause (ExecutorState has no
 * paused flag: a pause does not change the phase). */
export function isPaused(executor, events) {
  for (let i = events.length - 1; i >= 0; i--) {
    const k = events[i].kind;
    if (k === "pause") return true;
    if (k === "resume" || k === "abort" || k === "aborted" || k === "done" || k === "start") return false;
  }
  return !!(executor && typeof executor.last_event === "string" && executor.last_event.startsWith("paused"));
}

/** The current action in words. */
export function describeAction(st, ix, events) {
  const ex = st.executor;
  if (!ex) return ix ? "no executor state yet" : DASH;
  const phase = ex.phase;
  const cur = currentEntry(ix, ex.policy_node);
  const act = cur && cur.kind === "or" ? cur.action : ix && ix.view.current;
  const left = isNum(ex.timer_left_s) && ex.timer_left_s > 0 ? `, ${Math.round(ex.timer_left_s)} s left` : "";
  let text;
  switch (phase) {
    case "idle":
      text = ix ? "idle: waiting for start" : "idle: no policy loaded";
      break;
    case "moving":
      if (act && act.kind === "attempt") {
        text = `moving to ${nodeName(ix, act.to)} to attempt ${edgeLabel(ix, act.edge_id)}`;
      } else if (act && act.kind === "home") {
        text = "returning to start";
      } else if (act && isStartNode(ix, act.to)) {
        text = "returning to start";
      } else {
        text = act ? `moving to ${nodeName(ix, act.to)}` : "moving";
      }
      break;
    case "attempting": {
      const gp = st.global_path;
      let eid = gp && isNum(gp.edge_id) && gp.edge_id >= 0 ? gp.edge_id : act && act.edge_id;
      text = isNum(eid) && eid >= 0 ? `attempting ${edgeLabel(ix, eid)}${left}` : `attempting an edge${left}`;
      break;
    }
    case "sampling": {
      let tid = null;
      for (let i = events.length - 1; i >= 0; i--) {
        const d = events[i].data;
        if (events[i].kind === "sampling" && d && isNum(d.target_id)) {
          tid = d.target_id;
          break;
        }
      }
      if (tid === null && act) tid = act.to;
      text = `sampling at ${nodeName(ix, tid)}${left}`;
      break;
    }
    case "returning":
      text = "returning to start";
      break;
    case "done":
      text = "done";
      break;
    case "aborted":
      text = "aborted";
      break;
    default:
      text = phase ? String(phase) : DASH;
  }
  if (isPaused(ex, events) && phase !== "done" && phase !== "aborted") return `paused (${text})`;
  return text;
}

// ----------------------------------------------------------------- panel

export class Panel {
  constructor() {
    this.treeKey = null;
    this.treeCurrent = undefined;
    this.events = []; // oldest first
    this.seqs = new Set();
    this.health = null;
    this.healthAt = 0;
  }

  reset() {
    this.treeKey = null;
    this.treeCurrent = undefined;
    this.events = [];
    this.seqs.clear();
    this.health = null;
    $("events").innerHTML = "";
    for (const id of ["action", "expected", "policy-node", "battery", "armed-mode", "depth", "speed", "gps", "link"]) {
      setText(id, DASH);
    }
    for (const id of ["armed-mode", "link", "battery", "gps"]) $(id).classList.remove("armed", "bad");
    $("policy-tree").textContent = DASH;
    $("health-body").innerHTML = `<tr><td colspan="5">${DASH}</td></tr>`;
    this.renderPhase(null, false);
  }

  renderPhase(phase, paused) {
    const el = $("phase");
    const p = phase || "none";
    el.textContent = phase ? (paused ? `${phase} · paused` : phase) : DASH;
    el.className = `phase phase-${p}${paused ? " paused" : ""}`;
    el.setAttribute("data-phase", phase || "");
    el.setAttribute("data-paused", paused ? "1" : "0");
  }

  /** Action, phase, expected remaining, policy node. */
  renderAction(st, ix) {
    const ex = st.executor;
    const paused = isPaused(ex, this.events);
    const text = describeAction(st, ix, this.events);
    setText("action", text);
    $("action").setAttribute("data-phase", (ex && ex.phase) || "");
    this.renderPhase(ex ? ex.phase : null, paused && ex && ex.phase !== "done" && ex.phase !== "aborted");
    setText("policy-node", ex && ex.policy_node !== null && ex.policy_node !== undefined ? String(ex.policy_node) : DASH);
    let remaining = DASH;
    if (ix) {
      const cur = currentEntry(ix, ex && ex.policy_node);
      const done = ex && (ex.phase === "done");
      if (done) remaining = "0 m";
      else if (cur && isNum(ix.ctg.get(cur.id))) remaining = fmtDist(ix.ctg.get(cur.id));
      else if (isNum(ix.view.expected_cost)) remaining = `${fmtDist(ix.view.expected_cost)} (whole mission)`;
    }
    setText("expected", remaining);
    const phase = ex ? ex.phase : null;
    for (const id of ["cmd-force-t", "cmd-force-u"]) $(id).disabled = phase !== "attempting";
  }

  /** The skip-target select: unsampled targets of the policy. */
  renderSkip(ix, visited) {
    const sel = $("skip-target");
    const done = new Set(Array.isArray(visited) ? visited : []);
    const targets = ix ? (ix.view.nodes || []).filter((n) => n.target && !done.has(n.id)) : [];
    const key = targets.map((t) => t.id).join(",");
    if (sel.dataset.key !== key) {
      const keep = sel.value;
      sel.innerHTML = targets.length
        ? targets.map((t) => `<option value="${t.id}">${esc(t.name)}</option>`).join("")
        : `<option value="">no unsampled target</option>`;
      if (targets.some((t) => String(t.id) === keep)) sel.value = keep;
      sel.dataset.key = key;
    }
    $("cmd-skip").disabled = targets.length === 0;
  }

  // ------------------------------------------------------------- policy tree

  renderTree(ix, policyNode) {
    const box = $("policy-tree");
    if (!ix || !ix.tree.size) {
      if (this.treeKey !== "none") box.textContent = ix ? "empty policy" : "no policy loaded";
      this.treeKey = "none";
      return;
    }
    const key = ix;
    const cur = currentEntry(ix, policyNode);
    const curId = cur ? cur.id : null;
    if (this.treeKey === key && this.treeCurrent === curId) return;
    this.treeKey = key;
    this.treeCurrent = curId;
    // the current node's ancestors: their branches are open
    const up = new Set();
    if (curId !== null) {
      const stack = [curId];
      while (stack.length) {
        const n = stack.pop();
        if (up.has(n)) continue;
        up.add(n);
        for (const p of ix.parents.get(n) || []) stack.push(p);
      }
    }
    box.innerHTML = this.treeHtml(ix, up, curId);
    const el = box.querySelector(".tree-node.current");
    if (el) {
      // scroll the tree box (not the page) so that the current node is visible
      const top = el.offsetTop - box.offsetTop;
      if (top < box.scrollTop || top > box.scrollTop + box.clientHeight - el.offsetHeight) {
        box.scrollTop = Math.max(0, top - box.clientHeight / 3);
      }
    }
  }

  treeHtml(ix, open, curId) {
    const seen = new Set();
    const line = (t) => {
      const a = t.action || {};
      const cost = isNum(a.cost) && a.cost > 0 ? ` — ${fmtDist(a.cost)}` : "";
      const via = Array.isArray(a.via) && a.via.length ? ` via ${a.via.map((v) => esc(nodeName(ix, v))).join(", ")}` : "";
      if (a.kind === "move") return `go to <b>${esc(nodeName(ix, a.to))}</b>${via}${cost}`;
      if (a.kind === "home") return `return to start${via}${cost}`;
      if (a.kind === "attempt") {
        return `attempt <b>${esc(edgeLabel(ix, a.edge_id))}</b> from ${esc(nodeName(ix, a.to))}${via}${cost}`;
      }
      return esc(a.kind || "?");
    };
    const item = (id, inner) => {
      const cls = `tree-node${id === curId ? " current" : ""}`;
      return `<li class="${cls}" data-node="${id}" data-testid="tree-node-${id}">${inner}</li>`;
    };
    const chain = (start, depth) => {
      let out = "";
      let id = start;
      let guard = 0;
      while (id !== undefined && id !== null && guard++ < 1000) {
        const t = ix.tree.get(id);
        if (!t) break;
        if (seen.has(id)) {
          out += `<li class="tree-ref">… continue as at node ${id}</li>`;
          break;
        }
        seen.add(id);
        if (t.kind === "or") {
          out += item(id, `<span class="nid">${id}</span> ${line(t)}`);
          id = (t.children || [])[0];
          continue;
        }
        // AND: the two outcomes of the attempt
        const e = ix.edges.get(t.edge_id);
        const p = e && isNum(e.p_block) ? e.p_block : null;
        const [tOpen, tBlocked] = t.children || [];
        const branch = (child, label, cls) => {
          const isOpen = depth < 1 || open.has(child);
          return (
            `<details class="branch ${cls}"${isOpen ? " open" : ""}><summary>${label}</summary>` +
            `<ol class="chain">${chain(child, depth + 1)}</ol></details>`
          );
        };
        const pOpen = p === null ? "" : ` (p ${(1 - p).toFixed(2)})`;
        const pBlk = p === null ? "" : ` (p ${p.toFixed(2)})`;
        out += item(
          id,
          `<span class="nid">${id}</span> outcome of ${esc(edgeLabel(ix, t.edge_id))}` +
            branch(tOpen, `if open${pOpen}`, "br-open") +
            branch(tBlocked, `if blocked${pBlk}`, "br-blocked"),
        );
        break;
      }
      return out;
    };
    return `<ol class="chain root">${chain(ix.root, 0)}</ol>`;
  }

  // ------------------------------------------------------------- vehicle

  renderVehicle(st) {
    const v = st.vehicle;
    if (v) {
      const bv = isNum(v.battery_v) ? `${v.battery_v.toFixed(1)} V` : null;
      const bp = isNum(v.battery_pct) ? `${Math.round(v.battery_pct)} %` : null;
      setText("battery", [bv, bp].filter(Boolean).join(" · ") || DASH);
      const armed = v.armed === true ? "ARMED" : v.armed === false ? "disarmed" : DASH;
      setText("armed-mode", `${armed} · ${v.mode || DASH}${v.stale ? " (stale)" : ""}`);
      $("armed-mode").classList.toggle("armed", v.armed === true);
      setText("link", v.link_ok === true ? "ok" : v.link_ok === false ? "LOST" : DASH);
      $("link").classList.toggle("bad", v.link_ok === false);
      $("battery").classList.toggle("bad", isNum(v.battery_pct) && v.battery_pct < 20);
    } else {
      for (const id of ["battery", "armed-mode", "link"]) setText(id, DASH);
    }
    const d = st.depth;
    setText("depth", d && isNum(d.depth_m) ? `${d.depth_m.toFixed(1)} m${isNum(d.confidence) ? ` (conf. ${Math.round(d.confidence)} %)` : ""}` : DASH);
  }

  renderPose(st) {
    const p = st.pose;
    setText("speed", p && isNum(p.speed) ? `${p.speed.toFixed(1)} m/s` : DASH);
    if (p) {
      const fix = p.fix_ok === true ? "fix" : p.fix_ok === false ? "NO FIX" : DASH;
      setText("gps", `${fix}${isNum(p.hdop) ? `, hdop ${p.hdop.toFixed(1)}` : ""}${p.stale ? " (stale)" : ""}`);
      $("gps").classList.toggle("bad", p.fix_ok === false || !!p.stale);
    } else {
      setText("gps", DASH);
    }
  }

  // ------------------------------------------------------------- health

  setHealth(health) {
    this.health = health || null;
    this.healthAt = performance.now();
    this.renderHealth();
  }

  /** (Re)draw the health table; ages advance locally between pushes. */
  renderHealth() {
    const body = $("health-body");
    const h = this.health;
    const names = h ? Object.keys(h).sort() : [];
    if (!names.length) {
      body.innerHTML = `<tr><td colspan="5">${DASH}</td></tr>`;
      return;
    }
    const dt = (performance.now() - this.healthAt) / 1000;
    body.innerHTML = names
      .map((name) => {
        const s = h[name] || {};
        const status = ["ok", "degraded", "failed"].includes(s.status) ? s.status : "unknown";
        const age = isNum(s.age_s) ? s.age_s + dt : null;
        const stale = !!s.stale;
        return (
          `<tr data-service="${esc(name)}" data-status="${status}" data-stale="${stale ? 1 : 0}"` +
          ` class="${stale ? "stale" : ""}">` +
          `<td class="svc">${esc(name)}</td>` +
          `<td><span class="badge badge-${status}">${esc(s.status || DASH)}</span>` +
          `${stale ? ' <span class="badge badge-stale">stale</span>' : ""}</td>` +
          `<td class="msg">${esc(s.message || "") || DASH}</td>` +
          `<td class="num">${isNum(s.loop_hz) ? s.loop_hz.toFixed(1) : DASH}</td>` +
          `<td class="num">${fmtAge(age)}</td></tr>`
        );
      })
      .join("");
  }

  // ------------------------------------------------------------- events

  get lastSeq() {
    return this.events.length ? this.events[this.events.length - 1].seq : 0;
  }

  clearEvents() {
    this.events = [];
    this.seqs.clear();
    this.renderEvents();
  }

  /** Add events (any order, duplicates ignored); returns true when any was new. */
  addEvents(evs) {
    if (!Array.isArray(evs) || !evs.length) return false;
    let added = false;
    for (const e of evs) {
      if (!e || !isNum(e.seq) || this.seqs.has(e.seq)) continue;
      this.seqs.add(e.seq);
      this.events.push(e);
      added = true;
    }
    if (!added) return false;
    this.events.sort((a, b) => a.seq - b.seq);
    while (this.events.length > 500) this.seqs.delete(this.events.shift().seq);
    this.renderEvents();
    return true;
  }

  renderEvents() {
    const list = $("events");
    const shown = this.events.slice(-300).reverse();
    list.innerHTML = shown.length
      ? shown
          .map(
            (e) =>
              `<li data-seq="${e.seq}" data-kind="${esc(e.kind)}" class="ev ev-${esc(e.kind)}">` +
              `<span class="ev-time">${fmtTime(e.stamp)}</span> ` +
              `<span class="ev-kind">${esc(e.kind || "?")}</span> ` +
              `<span class="ev-text">${esc(e.text || "")}</span></li>`,
          )
          .join("")
      : `<li class="none">${DASH}</li>`;
  }
}
