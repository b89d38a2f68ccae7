/* The operator's map. Plain JS + vendored Leaflet; talks only to this OCU (no CDN).
 *
 * Query parameters: ?tiles=<url template with {z}/{x}/{y}> adds a background tile layer (off by
 * default: the field laptop usually has no internet), ?attribution=<text> credits it (shown as
 * text, never as HTML: a crafted link must not put markup on this page); ?period=<s> sets the
 * stream period.
 *
 * The API token is never kept by the page: it is sent once to /api/session, which answers with
 * an HttpOnly session cookie that no script can read (the Content-Security-Policy forbids inline
 * script besides). Requests that change something carry that cookie.
 *
 * A large swarm (more than LARGE_DRONES drones) is drawn on canvases, not one DOM element each:
 * the drones on one canvas redrawn per stream frame (a tooltip for the one under the pointer),
 * legs, pads and vertices through Leaflet's canvas renderer, legs merged per colour and style.
 * Vertices stay draggable where the view holds at most EDIT_IN_VIEW of them (zoom in to edit),
 * and the drone table lists at most TABLE_ROWS drones: those in trouble first, then those in view.
 *
 * window.ocuMap is a small read-only hook for tests and debugging: the Leaflet map, the last plan
 * and drones, and moveVertex(cell, vertex, lat, lon) — the very function a vertex drag calls;
 * scale() says what the large-swarm drawing shows (drones drawn, frames, editable vertices). */
"use strict";
(function () {
  const params = new URLSearchParams(location.search);
  const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2",
                  "#7f7f00", "#393b79", "#637939", "#843c39"];
  const color = (d) => COLORS[((d % COLORS.length) + COLORS.length) % COLORS.length];
  const $ = (id) => document.getElementById(id);
  const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));

  const LARGE_DRONES = 60;  // more than this: canvases, not one DOM marker per drone
  const EDIT_IN_VIEW = 150;  // draggable vertex markers where the view holds at most this many
  const TABLE_ROWS = 100;  // drone table rows in a large swarm
  const FRESH = { fresh: "#1f8f4e", due: "#f0b429", late: "#d1342b", never: "#9aa0a8" };

  const state = { plan: null, geo: null, drones: null, coverage: [], vertexMarkers: {}, droneMarkers: {},
                  vertexDots: {}, lastEventId: 0, connected: false, fitted: false, frames: 0, drawn: 0 };
  const large = () => !!state.plan && state.plan.cells.reduce((a, c) => a + c.k, 0) > LARGE_DRONES;

  // ---- map, scale bar, graticule, optional tiles ----------------------------------------------
  const map = L.map("map", { zoomSnap: 0.25, preferCanvas: false }).setView([0, 0], 2);
  L.control.scale({ metric: true, imperial: false, maxWidth: 160 }).addTo(map);
  if (params.get("tiles")) {
    L.tileLayer(params.get("tiles"), { maxZoom: 21, attribution: esc(params.get("attribution") || "") }).addTo(map);
  }
  map.createPane("grid").style.zIndex = 250;
  map.getPane("grid").style.pointerEvents = "none";
  const gridLayer = L.layerGroup().addTo(map);
  const planLayer = L.layerGroup().addTo(map);
  const droneLayer = L.layerGroup().addTo(map);
  const renderer = L.canvas({ padding: 0.2 });  // the plan of a large swarm

  function drawGrid() {
    gridLayer.clearLayers();
    const b = map.getBounds();
    const span = Math.max(b.getNorth() - b.getSouth(), 1e-9);
    const steps = [1e-5, 2e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 45];
    const step = steps.find((s) => span / s <= 8) || 45;
    const digits = Math.max(0, Math.ceil(-Math.log10(step)));
    const line = { pane: "grid", color: "#8a94a6", weight: 1, opacity: 0.6, interactive: false };
    const label = (latlng, text) => L.marker(latlng, { pane: "grid", interactive: false, keyboard: false,
      icon: L.divIcon({ className: "grid-label", html: text, iconSize: null, iconAnchor: [-2, -2] }) });
    for (let lat = Math.ceil(b.getSouth() / step) * step; lat <= b.getNorth(); lat += step) {
      gridLayer.addLayer(L.polyline([[lat, b.getWest()], [lat, b.getEast()]], line));
      gridLayer.addLayer(label([lat, b.getWest()], lat.toFixed(digits) + "°"));
    }
    for (let lon = Math.ceil(b.getWest() / step) * step; lon <= b.getEast(); lon += step) {
      gridLayer.addLayer(L.polyline([[b.getSouth(), lon], [b.getNorth(), lon]], line));
      gridLayer.addLayer(label([b.getNorth(), lon], lon.toFixed(digits) + "°"));
    }
  }
  map.on("moveend zoomend resize", drawGrid);

  // ---- the session (an HttpOnly cookie: the page never holds the token) -----------------------
  localStorage.removeItem("ocu.token");  // where pages before the session cookie kept it
  let signedIn = false;
  const token = () => signedIn;
  function showTokenState(text) {
    const el = $("token-state");
    el.textContent = text || (signedIn ? "token set" : "no token");
    el.dataset.state = signedIn ? "set" : "none";
  }
  async function checkSession() {
    try { signedIn = !!(await getJson("/api/session")).authenticated; } catch (_) { /* OCU away */ }
    showTokenState();
  }
  $("token-form").addEventListener("submit", async (e) => {
    e.preventDefault();
    const t = $("token").value.trim();
    $("token").value = "";
    const r = t ? await send("POST", "/api/session", { token: t }) : await send("DELETE", "/api/session");
    signedIn = !!t && r.ok;
    showTokenState(t && !r.ok ? `token refused: ${detail(r.doc) || "HTTP " + r.status}` : "");
  });
  checkSession();

  async function send(method, path, body) {
    const r = await fetch(path, { method, body: body === undefined ? undefined : JSON.stringify(body),
      credentials: "same-origin", headers: { "Content-Type": "application/json" } });
    let doc = null;
    try { doc = await r.json(); } catch (_) { doc = null; }
    return { status: r.status, ok: r.ok, doc };
  }
  async function post(path, body) {
    const r = await send("POST", path, body || {});
    if (r.status === 401) { signedIn = false; showTokenState("session ended: enter the token"); }
    return r;
  }
  async function getJson(path) {
    const r = await fetch(path, { cache: "no-store" });
    if (!r.ok) throw new Error(path + ": HTTP " + r.status);
    return r.json();
  }
  function message(el, text, bad) {
    el.hidden = false; el.textContent = text; el.classList.toggle("bad", !!bad);
    el.dataset.kind = bad ? "bad" : "ok";
  }
  const detail = (doc) => (doc && (doc.detail ? (typeof doc.detail === "string" ? doc.detail : JSON.stringify(doc.detail)) : doc.reason)) || "";

  // ---- the plan --------------------------------------------------------------------------------
  function showCertificate(c) {
    const pass = !!c.ok;
    const badge = $("cert");
    badge.className = "cert " + (pass ? "pass" : "fail");
    badge.dataset.ok = String(pass);
    badge.textContent = `certificate ${pass ? "PASS" : "FAIL"} · min clearance ${c.min_m.toFixed(2)} m`;
    const where = c.closest && c.closest.where;
    $("cert-detail").innerHTML =
      `<b>${pass ? "PASS" : "FAIL"}</b>: minimum clearance <b id="cert-min">${c.min_m.toFixed(2)}</b> m ` +
      `(required ${c.requirement_m.toFixed(1)} m)` +
      (c.closest ? `<br>closest: ${esc(c.closest.legs.join(" ✕ "))}` +
        (where ? ` at ${where.alt_m.toFixed(0)} m` : "") : "");
  }

  async function loadPlan() {
    const [plan, geo] = await Promise.all([getJson("/api/plan"), getJson("/api/plan/geojson")]);
    state.plan = plan; state.geo = geo;
    if (state.dragging) { state.redrawPending = true; } else { drawPlan(); }
    showCertificate(plan.clearance);
    fillSelects();
    if (!state.fitted) {
      const area = L.geoJSON(geo.features.filter((f) => f.properties.role !== "maintenance_site" || true));
      map.fitBounds(area.getBounds().pad(0.05));
      state.fitted = true;
    }
  }

  function drawPlan() {
    planLayer.clearLayers();
    state.vertexMarkers = {};
    state.vertexDots = {};
    const feats = state.geo.features;
    const ll = (c) => [c[1], c[0]];
    const big = large();
    const merged = {};  // a large swarm's legs: one canvas polyline per colour and style
    for (const f of feats) {
      const p = f.properties;
      if (p.role === "area") {
        planLayer.addLayer(L.geoJSON(f, { interactive: false, style: { color: "#445", weight: 1.5, dashArray: "6 4", fillColor: "#7fa7d9", fillOpacity: 0.08 } }));
      } else if (p.role === "leg" && big) {
        const key = color(p.drone) + " " + p.kind;
        (merged[key] = merged[key] || { drone: p.drone, kind: p.kind, lines: [] }).lines.push(f.geometry.coordinates.map(ll));
      } else if (p.role === "leg") {
        const flying = p.kind === "a1" || p.kind === "a2";
        const line = L.polyline(f.geometry.coordinates.map(ll), { color: color(p.drone), weight: flying ? 3 : 2,
          opacity: flying ? 0.85 : 0.6, className: `leg leg-${p.kind} leg-d${p.drone}`, dashArray: flying ? (p.kind === "a2" ? "10 5" : null) : "2 5" });
        line.bindTooltip(`drone ${p.drone}: ${esc(p.kind)} ${esc(p.label || "")}`, { sticky: true });
        planLayer.addLayer(line);
      }
    }
    for (const m of Object.values(merged)) {
      const flying = m.kind === "a1" || m.kind === "a2";
      planLayer.addLayer(L.polyline(m.lines, { renderer, interactive: false, color: color(m.drone),
        weight: flying ? 2 : 1, opacity: flying ? 0.8 : 0.55, dashArray: flying ? (m.kind === "a2" ? "8 4" : null) : "2 4" }));
    }
    for (const f of feats) {
      const p = f.properties;
      if (p.role === "pad" && big) {
        planLayer.addLayer(L.circleMarker(ll(f.geometry.coordinates), { renderer, interactive: false, radius: 2.5,
          color: color(p.drone), weight: 1, fillColor: "#fff", fillOpacity: 1 }));
      } else if (p.role === "pad") {
        planLayer.addLayer(L.circleMarker(ll(f.geometry.coordinates), { radius: 5, color: color(p.drone), weight: 2, fillColor: "#fff", fillOpacity: 1 })
          .bindTooltip(`pad of drone ${p.drone}`));
        planLayer.addLayer(L.marker(ll(f.geometry.coordinates), { interactive: false,
          icon: L.divIcon({ className: "pad", html: "P" + p.drone, iconSize: null, iconAnchor: [-6, 14] }) }));
      } else if (p.role === "maintenance_site") {
        planLayer.addLayer(L.marker(ll(f.geometry.coordinates), { title: "maintenance site",
          icon: L.divIcon({ className: "", html: '<span class="site">▣ maintenance site</span>', iconSize: null, iconAnchor: [8, 8] }) }));
      } else if (p.role === "min_clearance") {
        planLayer.addLayer(L.polyline(f.geometry.coordinates.map(ll), { color: p.ok ? "#1f8f4e" : "#b3261e", weight: 4 }));
      }
    }
    const c = state.plan.clearance;
    if (c.closest && c.closest.where) {
      const w = c.closest.where, good = !!c.ok;
      const m = L.circleMarker([w.lat, w.lon], { radius: 9, color: good ? "#1f8f4e" : "#b3261e", weight: 3, fillOpacity: 0.15 })
        .bindTooltip(`minimum clearance ${c.min_m.toFixed(2)} m (${good ? "PASS" : "FAIL"})<br>${esc(c.closest.legs.join("<br>"))}`);
      planLayer.addLayer(m);
      planLayer.addLayer(L.marker([w.lat, w.lon], { interactive: false,
        icon: L.divIcon({ className: "cert-mark", html: `<span id="cert-marker" class="${good ? "good" : "bad"}">min ${c.min_m.toFixed(1)} m</span>`, iconSize: null, iconAnchor: [-10, 6] }) }));
    }
    for (const cell of state.plan.cells) {
      for (const v of cell.vertices) {
        if (!big) { addVertex(cell, v); continue; }
        const dot = L.circleMarker([v.lat, v.lon], { renderer, interactive: false, radius: 4, color: "#1d2330",
          weight: 1, fillColor: FRESH.never, fillOpacity: 0.9 });
        planLayer.addLayer(dot);
        state.vertexDots[cell.index + ":" + v.vertex] = { dot, cell, v, f: "never" };
      }
    }
    if (big) editableInView();
    applyCoverage();
  }

  // a large swarm: draggable markers for the vertices in view, once few enough are
  function editableInView() {
    if (!large() || state.dragging) return;
    const b = map.getBounds();
    const inView = Object.entries(state.vertexDots).filter(([, d]) => b.contains([d.v.lat, d.v.lon]));
    const want = new Set(inView.length <= EDIT_IN_VIEW ? inView.map(([key]) => key) : []);
    for (const key of Object.keys(state.vertexMarkers)) {
      if (!want.has(key)) { planLayer.removeLayer(state.vertexMarkers[key]); delete state.vertexMarkers[key]; }
    }
    for (const key of want) {
      if (!state.vertexMarkers[key]) addVertex(state.vertexDots[key].cell, state.vertexDots[key].v);
    }
    applyCoverage();
  }
  map.on("moveend zoomend", editableInView);

  function addVertex(cell, v) {
    const key = cell.index + ":" + v.vertex;
    const home = L.latLng(v.lat, v.lon);
    const m = L.marker(home, { draggable: true, autoPan: false, title: `vertex ${v.vertex}`,
      icon: L.divIcon({ className: "", iconSize: [24, 24], iconAnchor: [12, 12],
        html: `<div class="vtx" data-cell="${cell.index}" data-vertex="${v.vertex}">${v.vertex}</div>` }) });
    m.bindTooltip(`vertex ${v.vertex}: waypoints ${v.vertex}^1 at ${cell.low_m} m, ${v.vertex}^2 at ${cell.high_m} m`, { direction: "top", offset: [0, -12] });
    // a redraw while the operator holds a vertex would drop the drag: hold it until release
    m.on("dragstart", () => { state.dragging = true; });
    m.on("dragend", async () => {
      state.dragging = false;
      const to = m.getLatLng();
      const res = await moveVertex(cell.index, v.vertex, to.lat, to.lng);
      if (!res.accepted) m.setLatLng(home);
      if (state.redrawPending) { state.redrawPending = false; drawPlan(); }
    });
    planLayer.addLayer(m);
    state.vertexMarkers[key] = m;
  }

  async function moveVertex(cell, vertex, lat, lon) {
    const msg = $("edit-msg");
    if (!token()) { message(msg, "enter the API token first", true); return { accepted: false, reason: "no token" }; }
    let r;
    try { r = await post(`/api/plan/cells/${cell}/vertices/${vertex}`, { lat, lon }); } catch (e) {
      message(msg, "edit not sent: " + e, true); return { accepted: false, reason: String(e) };
    }
    if (r.status === 200 && r.doc && r.doc.accepted) {
      message(msg, `vertex ${vertex} moved: accepted — min clearance ${r.doc.clearance.min_m.toFixed(2)} m`, false);
      msg.dataset.result = "accepted";
      await loadPlan();
      return r.doc;
    }
    const reason = detail(r.doc) || "HTTP " + r.status;
    message(msg, `vertex ${vertex} edit rejected: ${reason}`, true);
    msg.dataset.result = "rejected";
    return { accepted: false, reason };
  }

  function fillSelects() {
    const n = state.plan.cells.reduce((a, c) => a + c.k, 0);
    for (const id of ["launch-one-drone", "replace-drone"]) {
      const sel = $(id), keep = sel.value;
      sel.innerHTML = Array.from({ length: n }, (_, d) => `<option value="${d}">drone ${d}</option>`).join("");
      if (keep !== "") sel.value = keep;
    }
  }
  function fillSpares(spares) {
    const sel = $("replace-sysid"), keep = sel.value;
    const rot = (state.drones && state.drones.rotation) || {}, unfit = rot.unfit || {};
    const pct = (state.drones && state.drones.spare_battery) || {};
    const label = (s) => `sysid ${s}` + (unfit[s] ? " (cannot fly a round)"
      : (rot.charging || []).includes(s) ? ` (charging${pct[s] != null ? " " + pct[s] + "%" : ""})` : "");
    const html = spares.map((s) => `<option value="${s}">${esc(label(s))}</option>`).join("") || '<option value="">none</option>';
    if (sel.innerHTML !== html) { sel.innerHTML = html; if (spares.map(String).includes(keep)) sel.value = keep; }
  }

  // ---- live drones -----------------------------------------------------------------------------
  function droneIcon(d) {
    const a = d.airframe || {};
    const lost = !!a.lost;
    const hdg = Number(a.heading_deg || 0);
    const st = (a.agent && a.agent.state) || "–";
    return `<div class="drone${lost ? " lost" : ""}" data-drone="${d.drone}">` +
      `<svg width="30" height="30" viewBox="-15 -15 30 30"><g transform="rotate(${hdg})">` +
      `<path d="M0,-13 L8,9 L0,4 L-8,9 Z" fill="${lost ? "#777" : color(d.drone)}" stroke="#111" stroke-width="1.5"/></g></svg>` +
      `<span class="tag">#${d.swarm_id} · ${d.sysid ?? "–"}${lost ? " LOST" : " " + esc(st)}</span></div>`;
  }
  const PREFLIGHT = { passed: "ok", corrected: "set", refused: "REFUSED", unanswered: "no answer",
    checking: "…", stale: "again" };
  function preflightCell(a) {
    const pf = a && a.preflight;
    if (!pf) return `<td class="pf">–</td>`;
    const why = pf.note || "";
    const bad = pf.state === "refused" || pf.state === "unanswered";
    return `<td class="pf${bad ? " pf-bad" : ""}" title="${esc(why)}">${PREFLIGHT[pf.state] || esc(pf.state)}</td>`;
  }
  const legText = (ag) => (ag.leg_from != null ? `${ag.leg_from}→${ag.leg_to}` : "–");
  function tipText(d) {
    const a = d.airframe, ag = a.agent || {};
    return `drone ${d.drone} (swarm ID ${d.swarm_id}, sysid ${d.sysid})<br>` +
      `${a.lost ? "LOST" : esc(ag.state || "–")} · ${esc(a.mode || "")}${a.armed ? " armed" : ""}<br>` +
      `battery ${a.battery_pct}% · alt ${Number(a.alt_rel_m).toFixed(1)} m · leg ${esc(legText(ag))}` +
      (a.preflight ? `<br>preflight ${esc(a.preflight.state)}` : "");
  }
  // the recharge rotation's forecast: when a drone's ID next changes airframe
  function swapCell(d) {
    const rot = (state.drones && state.drones.rotation) || {};
    const f = (rot.byDrone || {})[d.drone];
    if (!f || f.departs_in_s == null) return `<td class="swap">–</td>`;
    const mins = Math.max(0, f.departs_in_s) / 60;
    const back = f.back_in_s == null ? "no charged airframe yet" : `back in ${(Math.max(0, f.back_in_s) / 60).toFixed(0)} min`;
    const why = `${f.told ? "lands at its next pass (staggered)" : "lands for energy"} in ${mins.toFixed(0)} min; ${back}`;
    return `<td class="swap${f.told ? " told" : ""}" title="${esc(why)}">${mins.toFixed(0)}′</td>`;
  }
  // an airframe the rotation refused: its battery cannot fly one round (said once, not relaunched)
  function batteryCell(d, a) {
    const pct = a && a.battery_pct != null ? a.battery_pct + "%" : "–";
    const bad = (((state.drones && state.drones.rotation) || {}).unfit || {})[d.sysid];
    if (!bad) return `<td>${pct}</td>`;
    const why = `cannot fly one round: a launch and a round need ${Math.round(100 * bad.need)}% of its battery, it holds ${Math.round(100 * bad.have)}%`;
    return `<td class="pf-bad" title="${esc(why)}">${pct} ✗</td>`;
  }
  function row(d) {
    const a = d.airframe, ag = (a && a.agent) || {};
    return `<tr class="${a && a.lost ? "lost" : ""}" data-drone="${d.drone}" data-lat="${a && a.lat != null ? a.lat : ""}" data-lon="${a && a.lon != null ? a.lon : ""}">` +
      `<td><span class="swatch sw${((d.drone % COLORS.length) + COLORS.length) % COLORS.length}"></span>${d.swarm_id}</td><td>${d.sysid ?? "–"}</td>` +
      `<td class="st">${a ? (a.lost ? "LOST" : esc(ag.state || a.mode || "–")) : "no airframe"}</td>` +
      batteryCell(d, a) + `<td>${esc(legText(ag))}</td>` +
      `<td>${a && a.alt_rel_m != null ? a.alt_rel_m.toFixed(0) + " m" : "–"}</td>` +
      `<td>${a && a.heading_deg != null ? a.heading_deg.toFixed(0) + "°" : "–"}</td>` +
      preflightCell(a) + swapCell(d) + `</tr>`;
  }
  // a large swarm's table: the drones in trouble first, then those in view, TABLE_ROWS at most
  function trouble(d) {
    const a = d.airframe;
    if (!a || a.lost) return true;
    const st = (a.agent || {}).state, pf = (a.preflight || {}).state;
    return st === "override" || st === "aborted" || pf === "refused" || pf === "unanswered";
  }
  function listed(doc) {
    if (!large()) return { drones: doc.drones, note: "" };
    const b = map.getBounds();
    const bad = doc.drones.filter(trouble);
    const seen = doc.drones.filter((d) => !trouble(d) && d.airframe.lat != null && b.contains([d.airframe.lat, d.airframe.lon]));
    const drones = bad.concat(seen).slice(0, TABLE_ROWS);
    return { drones, note: `${drones.length} of ${doc.drones.length}: in trouble first, then in view` };
  }
  function updateDrones(doc) {
    const rot = doc.rotation || {};
    rot.byDrone = {};
    for (const f of rot.drones || []) rot.byDrone[f.drone] = f;
    doc.rotation = rot;
    state.drones = doc;
    state.frames += 1;
    const shown = listed(doc);
    const rows = shown.drones.map(row).join("");
    if (rows !== state.rows) { $("drones").tBodies[0].innerHTML = rows; state.rows = rows; }
    if ($("drones-note").textContent !== shown.note) $("drones-note").textContent = shown.note;
    if (large()) {
      droneLayer.clearLayers();
      state.droneMarkers = {};
      drawDrones();
    } else {
      markDrones(doc);
    }
    fillSpares(doc.spares || []);
    const warn = $("link-warning"), text = (doc.link && doc.link.warning) || "";
    warn.hidden = !text;
    if (warn.textContent !== text) warn.textContent = text ? "⚠ " + text : "";
  }
  function markDrones(doc) {  // a small swarm: a DOM marker each, with its tag
    const seen = new Set();
    for (const d of doc.drones) {
      const a = d.airframe;
      const key = String(d.drone);
      seen.add(key);
      if (!a || a.lat == null) continue;
      let m = state.droneMarkers[key];
      const html = droneIcon(d);
      if (!m) {
        m = L.marker([a.lat, a.lon], { interactive: true, zIndexOffset: 1000,
          icon: L.divIcon({ className: "", html, iconSize: [30, 30], iconAnchor: [15, 15] }) });
        m.bindTooltip("");
        droneLayer.addLayer(m);
        state.droneMarkers[key] = m;
      } else {
        m.setLatLng([a.lat, a.lon]);
        const el = m.getElement();
        if (el && el.innerHTML !== html) el.innerHTML = html;
      }
      m.setTooltipContent(tipText(d));
    }
    for (const key of Object.keys(state.droneMarkers)) {
      if (!seen.has(key)) { droneLayer.removeLayer(state.droneMarkers[key]); delete state.droneMarkers[key]; }
    }
  }

  // ---- a large swarm's drones: one canvas over the map, redrawn per frame and per move ---------
  map.createPane("drones").style.zIndex = 450;  // above the plan, below markers and tooltips
  map.getPane("drones").style.pointerEvents = "none";
  const droneCanvas = L.DomUtil.create("canvas", "drone-canvas", map.getPane("drones"));
  let drawnPoints = [];  // [x, y, drone] of the last drawing, for the pointer's tooltip
  const hoverTip = L.tooltip({ direction: "top", offset: [0, -10] });
  function drawDrones() {
    const size = map.getSize(), dpr = window.devicePixelRatio || 1;
    if (droneCanvas.width !== Math.round(size.x * dpr) || droneCanvas.height !== Math.round(size.y * dpr)) {
      droneCanvas.width = Math.round(size.x * dpr); droneCanvas.height = Math.round(size.y * dpr);
      droneCanvas.style.width = size.x + "px"; droneCanvas.style.height = size.y + "px";
    }
    L.DomUtil.setPosition(droneCanvas, map.containerPointToLayerPoint([0, 0]));  // over the view
    const ctx = droneCanvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, size.x, size.y);
    drawnPoints = [];
    if (!large() || !state.drones) { state.drawn = 0; return; }
    const byFill = {};
    for (const d of state.drones.drones) {
      const a = d.airframe;
      if (!a || a.lat == null) continue;
      const p = map.latLngToContainerPoint([a.lat, a.lon]);
      if (p.x < -12 || p.y < -12 || p.x > size.x + 12 || p.y > size.y + 12) continue;
      drawnPoints.push([p.x, p.y, d]);
      const fill = a.lost ? "#777" : color(d.drone);
      (byFill[fill] = byFill[fill] || []).push([p.x, p.y, (Number(a.heading_deg || 0) * Math.PI) / 180]);
    }
    ctx.lineWidth = 1;
    ctx.strokeStyle = "#111";
    for (const [fill, marks] of Object.entries(byFill)) {  // one path per colour
      ctx.beginPath();
      for (const [x, y, h] of marks) {
        const c = Math.cos(h), s = Math.sin(h);
        const at = (u, v) => [x + u * c - v * s, y + u * s + v * c];  // the arrow, turned
        ctx.moveTo(...at(0, -9)); ctx.lineTo(...at(6, 7)); ctx.lineTo(...at(0, 3)); ctx.lineTo(...at(-6, 7));
        ctx.closePath();
      }
      ctx.fillStyle = fill;
      ctx.fill();
      ctx.stroke();
    }
    if (drawnPoints.length <= LARGE_DRONES) {  // zoomed in: each says who it is
      ctx.font = "11px sans-serif";
      ctx.fillStyle = "#1d2330";
      for (const [x, y, d] of drawnPoints) {
        ctx.fillText(`#${d.swarm_id} · ${d.sysid ?? "–"}${d.airframe.lost ? " LOST" : ""}`, x + 10, y - 6);
      }
    }
    state.drawn = drawnPoints.length;
  }
  map.on("move zoom resize", () => { if (large()) drawDrones(); });
  map.on("mousemove", (e) => {
    if (!large()) return;
    let best = null, within = 100;  // (10 px)^2
    for (const p of drawnPoints) {
      const dx = p[0] - e.containerPoint.x, dy = p[1] - e.containerPoint.y;
      if (dx * dx + dy * dy < within) { within = dx * dx + dy * dy; best = p[2]; }
    }
    if (best) {
      hoverTip.setLatLng([best.airframe.lat, best.airframe.lon]).setContent(tipText(best));
      if (!map.hasLayer(hoverTip)) hoverTip.addTo(map);
    } else if (map.hasLayer(hoverTip)) {
      map.removeLayer(hoverTip);
    }
  });

  // ---- coverage freshness ----------------------------------------------------------------------
  function freshness(v) {
    if (v.since_s == null) return "never";
    const worst = (state.plan && state.plan.revisit && state.plan.revisit.worst_s) || 60;
    return v.since_s <= worst ? "fresh" : v.since_s <= 1.5 * worst ? "due" : "late";
  }
  function applyCoverage() {
    for (const v of state.coverage) {
      const key = v.cell + ":" + v.vertex;
      const dot = state.vertexDots[key];
      const f = freshness(v);
      if (dot && dot.f !== f) { dot.f = f; dot.dot.setStyle({ fillColor: FRESH[f] }); }
      const m = state.vertexMarkers[key];
      const el = m && m.getElement() && m.getElement().querySelector(".vtx");
      if (!el) continue;
      el.classList.remove("fresh", "due", "late", "never");
      el.classList.add(f);
      el.dataset.freshness = f;
      el.title = v.since_s == null ? `vertex ${v.vertex}: not visited yet` : `vertex ${v.vertex}: visited ${v.since_s.toFixed(0)} s ago`;
    }
  }
  async function pollCoverage() {
    try { state.coverage = await getJson("/api/coverage"); applyCoverage(); } catch (_) { /* OCU away: keep the last */ }
  }

  // ---- events and alarms -----------------------------------------------------------------------
  function addEvent(e) {
    if (e.id <= state.lastEventId) return;
    state.lastEventId = e.id;
    const li = document.createElement("li");
    li.className = e.level;
    li.dataset.kind = e.kind;
    const t = new Date(e.at * 1000).toLocaleTimeString();
    li.innerHTML = `<time>${t}</time>${e.level === "alarm" ? "⚠ ALARM " : ""}${esc(e.kind)}: ${esc(e.message)}`;
    const list = $("events");
    list.insertBefore(li, list.firstChild);
    while (list.children.length > 300) list.removeChild(list.lastChild);
    if (e.level === "alarm") {
      const a = $("alarm");
      a.hidden = false;
      a.textContent = `⚠ ALARM ${t}: ${e.message}`;
    }
    if (e.kind === "plan" || e.kind.startsWith("edit")) loadPlan().catch(() => {});
  }
  async function catchUpEvents() {
    try {
      const from = state.lastEventId ? `after=${state.lastEventId}&` : "";  // first: the newest
      const evs = await getJson(`/api/events?${from}limit=500`);
      evs.forEach(addEvent);
    } catch (_) { /* retried on the next reconnect */ }
  }

  // ---- the live stream (EventSource reconnects by itself; we recreate it if it gives up) --------
  let es = null;
  function setConn(up) {
    state.connected = up;
    const c = $("conn");
    c.className = "conn " + (up ? "up" : "down");
    c.dataset.state = up ? "live" : "reconnecting";
    c.textContent = up ? "live" : "reconnecting…";
  }
  function connect() {
    const period = params.get("period") || "0.5";
    // (view=page: only what this page shows, a quarter of the whole document's bytes)
    es = new EventSource(`/api/stream?view=page&period=${encodeURIComponent(period)}`);
    es.onopen = () => { setConn(true); catchUpEvents(); if (!state.plan) loadPlan().catch(() => {}); };
    es.addEventListener("drones", (m) => { if (!state.connected) setConn(true); updateDrones(JSON.parse(m.data)); });
    es.addEventListener("event", (m) => addEvent(JSON.parse(m.data)));
    es.onerror = () => {
      setConn(false);
      if (es.readyState === EventSource.CLOSED) { es.close(); setTimeout(connect, 1500); }
    };
  }

  // ---- commands --------------------------------------------------------------------------------
  async function command(label, path, body) {
    const msg = $("cmd-msg");
    if (!token()) { message(msg, "enter the API token first", true); return; }
    try {
      const r = await post(path, body);
      message(msg, r.ok ? `${label}: ${done(r.doc)}` : r.status === 502
        ? `${label} NOT carried out: ${detail(r.doc)}`
        : `${label} refused: ${detail(r.doc) || "HTTP " + r.status}`, !r.ok);
      msg.dataset.result = r.ok ? "ok" : r.status === 502 ? "failed" : "refused";
    } catch (e) { message(msg, `${label}: not sent (${e})`, true); }
  }
  function done(doc) {  // what a 200 says was done
    const res = doc && doc.results;
    if (!res) return "ok";
    const ids = Object.keys(res);
    return ids.length ? `accepted by drone${ids.length > 1 ? "s" : ""} ${ids.join(", ")}` : "no drone was in the air";
  }
  $("btn-launch-all").onclick = () => command("launch all", "/api/commands/launch", { drones: null });
  $("btn-launch-one").onclick = () => {
    const d = Number($("launch-one-drone").value);
    command(`launch drone ${d}`, "/api/commands/launch", { drones: [d] });
  };
  $("btn-replace").onclick = () => {
    const drone = Number($("replace-drone").value), sysid = Number($("replace-sysid").value);
    if (!sysid) { message($("cmd-msg"), "no spare airframe to replace with", true); return; }
    command(`replace drone ${drone} with sysid ${sysid}`, "/api/commands/replace", { drone, sysid });
  };
  $("btn-stop").onclick = () => command("STOP", "/api/commands/stop", { drones: null });
  $("btn-land-now").onclick = () => command("LAND NOW", "/api/commands/land-now", { drones: null });

  const scale = () => ({ large: large(), frames: state.frames, drawn: state.drawn,
    editable: Object.keys(state.vertexMarkers).length, dots: Object.keys(state.vertexDots).length,
    rows: $("drones").tBodies[0].rows.length, markers: Object.keys(state.droneMarkers).length });
  window.ocuMap = { map, state, moveVertex, loadPlan, scale };
  loadPlan().catch((e) => message($("edit-msg"), "plan not loaded: " + e, true));
  connect();
  setInterval(pollCoverage, 2000);
  pollCoverage();
})();
