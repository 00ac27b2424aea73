// The Leaflet map: base tiles, policy graph, targets, boat, track, paths, occupancy grid.
//
// Geometry arrives in ENU metres; every layer keeps its ENU source so that a change of the
// mission origin re-projects everything (setProjection). Leaflet is the global L
// (static/vendor/leaflet/leaflet.js, loaded by index.html before the modules).

import { isNum, yawToBearing } from "./geo.js";

const L = window.L;

export const DEFAULT_COLOURS = { T: "#00a651", U: "#e00000", A: "#ffc800" };
const DET_EDGE = "#f2f2f2";
const GLOBAL_PATH = "#d100d1";
const LOCAL_PATH = "#00b7ff";
const LOCAL_BAD = "#e00000";
const TRACK = "#ffffff";
const TARGET = "#ffffff";

const BOAT_SVG =
  '<svg class="boat-svg" viewBox="-20 -20 40 40" width="40" height="40" aria-hidden="true">' +
  '<path d="M0,-17 L11,13 L0,7 L-11,13 Z" fill="#ff6a00" stroke="#000" stroke-width="3" ' +
  'stroke-linejoin="round"/></svg>';

function pts(list) {
  return Array.isArray(list) ? list.filter((p) => Array.isArray(p) && isNum(p[0]) && isNum(p[1])) : [];
}

export class MapView {
  /**
   * @param {HTMLElement} el the map container
   * @param {object} config /api/config
   * @param {(path: string, params?: object) => string} urlFn api.url
   */
  constructor(el, config, urlFn) {
    this.url = urlFn;
    this.colours = { ...DEFAULT_COLOURS, ...((config && config.edge_colours) || {}) };
    const tiles = config ? config.tiles : null;
    // The attribution of the tiles' source (a fetched map's licence asks for it), no ad.
    const attribution = tiles && typeof tiles.attribution === "string" ? tiles.attribution : "";
    const opts = { zoomControl: true, attributionControl: !!attribution, maxZoom: 22, minZoom: 1 };
    this.map = L.map(el, opts).setView([0, 0], 2);
    if (attribution) this.map.attributionControl.setPrefix(false);
    this.hasTiles = !!tiles;
    if (tiles) {
      const tOpts = { maxZoom: 22, noWrap: true, attribution };
      if (isNum(tiles.minzoom)) {
        tOpts.minZoom = tiles.minzoom;
        this.map.setMinZoom(tiles.minzoom);
      }
      if (isNum(tiles.maxzoom)) tOpts.maxNativeZoom = tiles.maxzoom;
      const b = tiles.bounds;
      if (Array.isArray(b) && b.length === 4 && b.every(isNum)) {
        tOpts.bounds = L.latLngBounds([b[1], b[0]], [b[3], b[2]]);
      }
      // {z}/{x}/{y} stay literal in the path; url() only adds ?token= when needed.
      L.tileLayer(this.url("/tiles/{z}/{x}/{y}"), tOpts).addTo(this.map);
      const c = tiles.center;
      if (Array.isArray(c) && c.length >= 2 && isNum(c[0]) && isNum(c[1])) {
        this.map.setView([c[1], c[0]], isNum(c[2]) ? c[2] : 15);
      } else if (tOpts.bounds) {
        this.map.fitBounds(tOpts.bounds);
      }
    } else {
      el.classList.add("no-tiles");
    }
    L.control.scale({ imperial: false, maxWidth: 160, position: "topright" }).addTo(this.map);
    this.addViewControl();

    const panes = { grid: 250, graph: 410, paths: 420, track: 430, marks: 610, boat: 650 };
    for (const [name, z] of Object.entries(panes)) {
      this.map.createPane(name).style.zIndex = String(z);
    }
    this.map.getPane("grid").style.pointerEvents = "none";
    this.renderer = L.svg({ padding: 0.5 });

    this.proj = null;
    this.fitted = false;
    this.policySettled = false; // the first fit waits until we know whether there is a policy
    this.src = { policy: null, track: [], global: null, local: null, pose: null, grid: null, letters: null };
    this.layers = {
      graph: L.layerGroup().addTo(this.map),
      track: null,
      global: null,
      local: null,
      boat: null,
      grid: null,
    };
    this.stoch = new Map(); // edge id -> {line, casing}
    this.targets = new Map(); // node id -> circleMarker
    this.activeEdge = -1;
  }

  ll(x, y) {
    return this.proj.toLatLng(x, y);
  }

  lls(list) {
    return pts(list).map((p) => this.ll(p[0], p[1]));
  }

  /** Change the ENU frame (null = unknown): re-project everything. */
  setProjection(proj) {
    const same = (a, b) => a && b && a.lat0 === b.lat0 && a.lon0 === b.lon0;
    if ((proj === null && this.proj === null) || (same(proj, this.proj) && !!proj.fallback === !!this.proj.fallback)) return;
    if (this.proj && this.proj.fallback && proj && !proj.fallback) this.fitted = false; // the real frame: fit again
    this.proj = proj;
    this.redrawAll();
  }

  redrawAll() {
    this.drawPolicy(this.src.policy);
    this.setTrack(this.src.track);
    this.setGlobalPath(this.src.global);
    this.setLocalPath(this.src.local);
    if (this.src.grid) this.setGrid(this.src.grid.section, this.src.grid.imgUrl);
    else this.clearGrid();
    this.setPose(this.src.pose);
  }

  // ------------------------------------------------------------- policy graph

  /** The policy view, or null when the vehicle has none (after /api/policy answered). */
  setPolicy(view) {
    this.src.policy = view;
    this.policySettled = true;
    this.drawPolicy(view);
    if (!this.fitted) this.fit();
  }

  drawPolicy(view) {
    this.layers.graph.clearLayers();
    this.stoch.clear();
    this.targets.clear();
    if (!view || !this.proj) return;
    const g = this.layers.graph;
    for (const e of view.edges || []) {
      const ll = this.lls(e.points);
      if (ll.length < 2) continue;
      L.polyline(ll, {
        pane: "graph", renderer: this.renderer, color: DET_EDGE, weight: 2.5, opacity: 0.9,
        interactive: false, className: "edge-det",
      }).addTo(g);
    }
    for (const e of view.stochastic_edges || []) {
      const ll = this.lls(e.points);
      if (ll.length < 2) continue;
      const casing = L.polyline(ll, {
        pane: "graph", renderer: this.renderer, color: "#000", weight: 12, opacity: 0.85,
        interactive: false, className: "edge-casing",
      }).addTo(g);
      const status = e.status in this.colours ? e.status : "A";
      const line = L.polyline(ll, {
        pane: "graph", renderer: this.renderer, color: this.colours[status], weight: 7, opacity: 1,
        className: `edge-stoch edge-${e.id} status-${status}`,
      }).addTo(g);
      line.bindTooltip(`edge ${e.id} (${e.kind || "stochastic"}), p_block ${fmtP(e.p_block)}`, {
        sticky: true,
      });
      const path = line.getElement();
      if (path) {
        path.setAttribute("data-testid", `edge-${e.id}`);
        path.setAttribute("data-edge-id", String(e.id));
        path.setAttribute("data-status", status);
      }
      this.stoch.set(e.id, { line, casing, status });
    }
    if (this.src.letters) this.setEdgeStatuses(this.src.letters);
    this.setActiveEdge(this.activeEdge);

    for (const n of view.nodes || []) {
      if (!isNum(n.x) || !isNum(n.y)) continue;
      const at = this.ll(n.x, n.y);
      if (n.start) {
        const icon = L.divIcon({
          className: "start-icon",
          html: '<div class="start-box" data-testid="start">S</div>',
          iconSize: [30, 30],
          iconAnchor: [15, 15],
        });
        L.marker(at, { icon, pane: "marks", keyboard: false, title: `start (${n.name})` }).addTo(g);
      } else if (n.target) {
        // a black casing under a white ring: visible on water, land and the grey background
        L.circleMarker(at, {
          pane: "marks", renderer: this.renderer, radius: 10, weight: 8, color: "#000",
          fill: false, opacity: 1, interactive: false, className: "target-casing",
        }).addTo(g);
        const m = L.circleMarker(at, {
          pane: "marks", renderer: this.renderer, radius: 10, weight: 3.5, color: TARGET,
          fillColor: TARGET, fillOpacity: n.sampled ? 1 : 0, opacity: 1,
          className: `target target-${n.id}`,
        }).addTo(g);
        m.bindTooltip(n.name, { permanent: true, direction: "right", offset: [10, 0], className: "target-label" });
        const el = m.getElement();
        if (el) {
          el.setAttribute("data-testid", `target-${n.id}`);
          el.setAttribute("data-sampled", n.sampled ? "1" : "0");
        }
        this.targets.set(n.id, m);
      }
    }
    if (this.src.visited) this.setVisited(this.src.visited);
    if (!this.fitted && this.policySettled) this.fit();
  }

  /** Recolour stochastic edges from executor.edges letters (list or string). */
  setEdgeStatuses(letters) {
    if (letters === null || letters === undefined) return;
    this.src.letters = letters;
    for (const [id, rec] of this.stoch) {
      const s = letters[id];
      if (!(s in this.colours) || s === rec.status) continue;
      rec.status = s;
      rec.line.setStyle({ color: this.colours[s] });
      const el = rec.line.getElement();
      if (el) {
        el.classList.remove("status-A", "status-T", "status-U");
        el.classList.add(`status-${s}`);
        el.setAttribute("data-status", s);
      }
    }
  }

  /** Highlight the stochastic edge being attempted (-1 = none). */
  setActiveEdge(id) {
    this.activeEdge = isNum(id) ? id : -1;
    for (const [eid, rec] of this.stoch) {
      const el = rec.line.getElement();
      if (el) el.classList.toggle("edge-active", eid === this.activeEdge);
    }
  }

  setVisited(visited) {
    this.src.visited = visited;
    const set = new Set(Array.isArray(visited) ? visited : []);
    for (const [id, m] of this.targets) {
      const on = set.has(id);
      m.setStyle({ fillOpacity: on ? 1 : 0 });
      const el = m.getElement();
      if (el) el.setAttribute("data-sampled", on ? "1" : "0");
    }
  }

  /** Fit the view to the policy graph and the boat (once per vehicle, on first data). */
  fit() {
    if (!this.proj) return;
    const ll = [];
    const v = this.src.policy;
    if (v) for (const n of v.nodes || []) if (isNum(n.x) && isNum(n.y)) ll.push(this.ll(n.x, n.y));
    const p = this.src.pose;
    if (p && isNum(p.x) && isNum(p.y)) ll.push(this.ll(p.x, p.y));
    if (!ll.length) return;
    this.fitted = true;
    if (ll.length === 1) this.map.setView(ll[0], 17);
    else this.map.fitBounds(L.latLngBounds(ll), { padding: [30, 30], maxZoom: 18 });
  }

  // ------------------------------------------------------------- boat and track

  /** Place the boat; returns the marker element when drawn (for the test hooks). */
  setPose(pose) {
    this.src.pose = pose;
    if (!pose || !this.proj || !isNum(pose.x) || !isNum(pose.y)) {
      if (this.layers.boat) {
        this.layers.boat.remove();
        this.layers.boat = null;
      }
      return null;
    }
    const at = this.ll(pose.x, pose.y);
    if (!this.layers.boat) {
      const icon = L.divIcon({
        className: "boat-icon",
        html: `<div class="boat-rot">${BOAT_SVG}</div>`,
        iconSize: [40, 40],
        iconAnchor: [20, 20],
      });
      this.layers.boat = L.marker(at, { icon, pane: "boat", keyboard: false, interactive: false }).addTo(this.map);
      const el = this.layers.boat.getElement();
      el.id = "boat";
      el.setAttribute("data-testid", "boat");
    } else {
      this.layers.boat.setLatLng(at);
    }
    const el = this.layers.boat.getElement();
    const yaw = isNum(pose.yaw) ? pose.yaw : 0;
    const rot = el.firstElementChild;
    if (rot) rot.style.transform = `rotate(${yawToBearing(yaw).toFixed(1)}deg)`;
    el.setAttribute("data-x", String(pose.x));
    el.setAttribute("data-y", String(pose.y));
    el.setAttribute("data-yaw", String(yaw));
    el.setAttribute("data-stamp", String(pose.stamp));
    el.classList.toggle("stale", !!pose.stale);
    if (!this.fitted && this.policySettled) this.fit();
    return el;
  }

  setTrack(points) {
    this.src.track = pts(points).slice(-5000);
    if (this.layers.track) this.layers.track.remove();
    this.layers.track = null;
    if (!this.proj) return;
    this.layers.track = L.polyline(this.lls(this.src.track), {
      pane: "track", renderer: this.renderer, color: TRACK, weight: 2.5, opacity: 0.9,
      interactive: false, className: "track",
    }).addTo(this.map);
  }

  appendTrack(points) {
    const add = pts(points);
    if (!add.length) return;
    this.src.track.push(...add);
    if (this.src.track.length > 6000) {
      this.setTrack(this.src.track.slice(-5000));
      return;
    }
    if (!this.proj || !this.layers.track) return;
    for (const p of add) this.layers.track.addLatLng(this.ll(p[0], p[1]));
  }

  // ------------------------------------------------------------- paths

  setGlobalPath(gp) {
    this.src.global = gp;
    if (this.layers.global) this.layers.global.remove();
    this.layers.global = null;
    if (!gp || !this.proj) return;
    const ll = this.lls(gp.points);
    if (ll.length < 2) return;
    this.layers.global = L.polyline(ll, {
      pane: "paths", renderer: this.renderer, color: GLOBAL_PATH, weight: 4, opacity: 0.95,
      interactive: false, className: "global-path",
    }).addTo(this.map);
  }

  setLocalPath(lp) {
    this.src.local = lp;
    if (this.layers.local) this.layers.local.remove();
    this.layers.local = null;
    if (!lp || !this.proj) return;
    const ll = this.lls(lp.points);
    if (ll.length < 2) return;
    const ok = lp.feasible !== false;
    this.layers.local = L.polyline(ll, {
      pane: "paths", renderer: this.renderer, color: ok ? LOCAL_PATH : LOCAL_BAD, weight: 4,
      opacity: 1, dashArray: "8 6", interactive: false,
      className: `local-path ${ok ? "feasible" : "infeasible"}`,
    }).addTo(this.map);
  }

  // ------------------------------------------------------------- occupancy grid

  /** Show the grid PNG at imgUrl over map section {origin_x, origin_y, resolution, width, height}. */
  setGrid(section, imgUrl) {
    if (!section) return this.clearGrid();
    const { origin_x: ox, origin_y: oy, resolution: r, width: w, height: h } = section;
    if (![ox, oy, r, w, h].every(isNum)) return this.clearGrid();
    this.src.grid = { section, imgUrl };
    if (!this.proj) return;
    const bounds = L.latLngBounds(this.ll(ox, oy), this.ll(ox + w * r, oy + h * r));
    if (!this.layers.grid) {
      this.layers.grid = L.imageOverlay(imgUrl, bounds, {
        pane: "grid", opacity: 1, interactive: false, className: "grid-overlay",
      }).addTo(this.map);
      const img = this.layers.grid.getElement();
      if (img) {
        img.setAttribute("data-testid", "grid");
        img.addEventListener("error", () => img.classList.add("grid-missing"));
        img.addEventListener("load", () => img.classList.remove("grid-missing"));
      }
    } else {
      this.layers.grid.setBounds(bounds);
      this.layers.grid.setUrl(imgUrl);
    }
  }

  clearGrid() {
    this.src.grid = null;
    if (this.layers.grid) this.layers.grid.remove();
    this.layers.grid = null;
  }

  /** Forget everything (vehicle switch). */
  reset() {
    this.src = { policy: null, track: [], global: null, local: null, pose: null, grid: null, letters: null };
    this.fitted = false;
    this.policySettled = false;
    this.activeEdge = -1;
    this.proj = null;
    this.redrawAll();
  }

  /** Buttons "boat" (centre on the boat) and "all" (fit the mission graph). */
  addViewControl() {
    const self = this;
    const Ctl = L.Control.extend({
      options: { position: "topleft" },
      onAdd() {
        const box = L.DomUtil.create("div", "leaflet-bar view-ctl");
        const mk = (id, text, title, fn) => {
          const a = L.DomUtil.create("a", "view-btn", box);
          a.id = id;
          a.href = "#";
          a.textContent = text;
          a.title = title;
          a.setAttribute("role", "button");
          a.setAttribute("data-testid", id);
          L.DomEvent.on(a, "click", (ev) => {
            L.DomEvent.preventDefault(ev);
            L.DomEvent.stopPropagation(ev);
            fn();
          });
        };
        mk("view-boat", "boat", "centre on the boat", () => self.centreBoat());
        mk("view-all", "all", "show the whole mission", () => self.fit());
        L.DomEvent.disableClickPropagation(box);
        return box;
      },
    });
    new Ctl().addTo(this.map);
  }

  centreBoat() {
    const p = this.src.pose;
    if (!p || !this.proj || !isNum(p.x) || !isNum(p.y)) return;
    this.map.setView(this.ll(p.x, p.y), Math.max(this.map.getZoom(), 17));
  }

  invalidate() {
    this.map.invalidateSize();
  }
}

function fmtP(p) {
  return isNum(p) ? p.toFixed(2) : "?";
}
