// The status page: polls live.json (the status and the new history, read-only) once a second, draws
// the compass card and the last hour's plots as plain SVG. No chart library: the page
// must work with no network at the user's site (no CDN) and stay a few kB.
"use strict";
(function () {
  const SVGNS = "http://www.w3.org/2000/svg";
  const POLL_MS = 1000;
  const HOUR_S = 3600;
  const MOTIONS = ["still", "swaying", "moving"];
  const VERDICT = { A: ["valid", "ok"], E: ["estimated", "warn"], V: ["invalid", "bad"] };
  const hist = { seq: 0, max_len: HOUR_S, t_s: [], heading_deg: [], heading_sigma_deg: [], base_motion: [] };
  const $ = (id) => document.getElementById(id);

  function el(name, attrs, parent, text) {
    const e = document.createElementNS(SVGNS, name);
    for (const k in attrs) e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    if (parent) parent.appendChild(e);
    return e;
  }

  function fmt(v, digits) {
    return typeof v === "number" && isFinite(v) ? v.toFixed(digits) : "---";
  }

  // ------------------------------------------------------------ compass card
  function buildCard() {
    const card = $("card");
    const c = 110;
    for (let d = 0; d < 360; d += 5) {
      const len = d % 30 === 0 ? 14 : d % 10 === 0 ? 9 : 5;
      const a = (d * Math.PI) / 180;
      const r0 = 104, r1 = 104 - len;
      el("line", {
        x1: c + r0 * Math.sin(a), y1: c - r0 * Math.cos(a),
        x2: c + r1 * Math.sin(a), y2: c - r1 * Math.cos(a),
        class: d % 30 === 0 ? "tick major" : "tick",
      }, card);
      if (d % 30 === 0) {
        const names = { 0: "N", 90: "E", 180: "S", 270: "W" };
        const label = names[d] || String(d / 10);
        const cls = "card-label" + (names[d] ? " cardinal" : "") + (d === 0 ? " north" : "");
        // labels upright on the card (rotated with it): the way a gyro repeater reads
        el("text", { x: c, y: c - 70, class: cls, transform: `rotate(${d} ${c} ${c})` }, card, label);
      }
    }
  }

  function setCard(headingDeg) {
    const card = $("card");
    if (typeof headingDeg === "number") {
      // the card turns under the fixed lubber line: heading H puts H at the top
      card.setAttribute("transform", `rotate(${(-headingDeg).toFixed(2)} 110 110)`);
      card.dataset.headingDeg = headingDeg.toFixed(2);
      card.classList.remove("stale");
    } else {
      card.dataset.headingDeg = "";
      card.classList.add("stale");
    }
    $("card-heading").textContent = typeof headingDeg === "number" ? headingDeg.toFixed(1) + "\u00b0" : "---";
  }

  // ------------------------------------------------------------ values
  function badge(id, text, cls) {
    const e = $(id);
    e.textContent = text;
    e.className = "badge" + (cls ? " " + cls : "");
  }

  function unitOf(key) {
    if (key.endsWith("_mps")) return "m/s";
    if (key.endsWith("_m")) return "m";
    if (key.endsWith("_deg")) return "deg";
    if (key.endsWith("_s")) return "s";
    return "";
  }

  // heave, surge, sway: shown only when the daemon reports them (top level or a "heave" block)
  function motionRows(s) {
    const rows = [];
    for (const k of Object.keys(s)) {
      if (/^(heave|surge|sway)/.test(k) && typeof s[k] === "number") rows.push([k, s[k]]);
    }
    const block = s.heave;
    if (block && typeof block === "object") {
      for (const k of Object.keys(block)) {
        if (typeof block[k] === "number") rows.push(["heave." + k, block[k]]);
      }
    }
    const body = $("heave-rows");
    body.hidden = rows.length === 0;
    body.textContent = "";
    for (const [k, v] of rows) {
      const tr = document.createElement("tr");
      const th = document.createElement("th");
      th.textContent = k.replace(/_(mps|m|deg|s)$/, "").replace(/_/g, " ");
      const td = document.createElement("td");
      td.textContent = fmt(v, 3) + " " + unitOf(k);
      tr.append(th, td);
      body.appendChild(tr);
    }
  }

  function aiding(a) {
    const body = $("aiding").tBodies[0];
    body.textContent = "";
    const table = $("aiding");
    table.hidden = !a || !a.enabled;
    if (table.hidden) {
      badge("aiding_state", "off", "");
      return;
    }
    badge("aiding_state", a.lost ? "lost" : "ok", a.lost ? "bad" : "ok");
    const recs = a.records || {};
    for (const name of Object.keys(recs)) {
      const r = recs[name];
      const tr = document.createElement("tr");
      for (const v of [name, r.received, r.used, r.rejected, r.dropped_rate]) {
        const td = document.createElement("td");
        td.textContent = v === undefined ? "" : String(v);
        tr.appendChild(td);
      }
      body.appendChild(tr);
    }
  }

  // the daemon's alerts (when it reports them): the ones not normal, one row each
  function alerts(list) {
    const section = $("alerts-section");
    section.hidden = !Array.isArray(list);
    if (section.hidden) return;
    const body = $("alerts").tBodies[0];
    body.textContent = "";
    const raised = list.filter((a) => a.state !== "normal");
    const active = raised.filter((a) => String(a.state).startsWith("active"));
    badge("alerts_state", active.length ? active.length + " active" : "none active", active.length ? "bad" : "ok");
    $("alerts").hidden = raised.length === 0;
    for (const a of raised) {
      const tr = document.createElement("tr");
      const since = typeof a.since_s === "number" ? a.since_s.toFixed(0) + " s" : "";
      for (const v of [a.id, a.name, String(a.state).replace(/_/g, " "), since, a.reason || ""]) {
        const td = document.createElement("td");
        td.textContent = v === undefined || v === null ? "" : String(v);
        tr.appendChild(td);
      }
      body.appendChild(tr);
    }
  }

  function render(s) {
    setCard(s.heading_deg);
    $("heading").textContent = fmt(s.heading_deg, 2);
    $("heading_sigma").textContent = fmt(s.heading_sigma_deg, 3);
    $("roll").textContent = fmt(s.roll_deg, 2);
    $("pitch").textContent = fmt(s.pitch_deg, 2);
    $("rot").textContent = fmt(s.rate_of_turn_dps, 3);
    motionRows(s);
    const st = String(s.state || "---");
    const stCls = /ALIGNED|NAVIGATING/.test(st) ? "ok" : /DEGRADED|ALIGNING|MOTION/.test(st) ? "warn" : "bad";
    badge("state", st, stCls);
    $("state_reason").textContent = s.state_reason || "";
    const v = VERDICT[s.ths_mode] || ["---", ""];
    badge("integrity", v[0], v[1]);
    $("integrity_reason").textContent = s.ths_mode_reason || "";
    const bm = s.base_motion;
    badge("base_motion", bm || "---", bm === "still" ? "ok" : bm === "swaying" ? "warn" : bm ? "bad" : "");
    $("method").textContent = s.method_used ? "method " + s.method_used : "";
    const rate = typeof s.input_rate_hz === "number" ? s.input_rate_hz.toFixed(1) + " Hz" : "no data";
    $("input").textContent = (s.connected ? "connected, " : "not connected, ") + rate + ", " + s.samples + " samples";
    $("uptime").textContent = fmt(s.uptime_s, 0) + " s";
    aiding(s.aiding);
    alerts(s.alerts);
  }

  // ------------------------------------------------------------ plots
  function drawPlot(svg, xs, ys, opt) {
    const W = 600, H = Number(svg.getAttribute("viewBox").split(" ")[3]);
    const L = 52, R = 6, T = 6, B = 16;
    svg.textContent = "";
    const now = xs.length ? xs[xs.length - 1] : Date.now() / 1000;
    const t0 = now - HOUR_S;
    let lo = opt.min, hi = opt.max;
    if (hi === undefined) {
      hi = 0;
      for (const y of ys) if (typeof y === "number" && y > hi) hi = y;
      hi = hi > 0 ? hi * 1.1 : 1;
    }
    const px = (t) => L + ((t - t0) / HOUR_S) * (W - L - R);
    const py = (y) => T + (1 - (y - lo) / (hi - lo)) * (H - T - B);
    for (const g of opt.grid(lo, hi)) {
      el("line", { x1: L, x2: W - R, y1: py(g[0]), y2: py(g[0]), class: "grid" }, svg);
      el("text", { x: L - 4, y: py(g[0]) + 3, class: "axis", "text-anchor": "end" }, svg, g[1]);
    }
    for (const [m, label] of [[60, "-60 min"], [30, "-30 min"], [0, "now"]]) {
      el("text", { x: px(now - m * 60), y: H - 3, class: "axis", "text-anchor": m ? "start" : "end" }, svg, label);
    }
    let d = "", prevX = null, prevY = null;
    for (let i = 0; i < xs.length; i++) {
      const y = ys[i];
      if (typeof y !== "number" || xs[i] < t0) { prevY = null; continue; }
      const X = px(xs[i]).toFixed(1), Y = py(y).toFixed(1);
      // a gap in the data, or the heading wrapping through north: lift the pen
      const jump = prevY !== null && opt.wrap && Math.abs(y - prevY) > opt.wrap;
      const gap = prevX !== null && xs[i] - prevX > 5;
      if (prevY === null || jump || gap) d += `M${X} ${Y}`;
      else if (opt.step) d += `H${X}V${Y}`;
      else d += `L${X} ${Y}`;
      prevX = xs[i]; prevY = y;
    }
    if (d) el("path", { d: d, class: "trace" }, svg);
    else el("text", { x: W / 2, y: H / 2, class: "empty" }, svg, "no data yet");
  }

  function plots() {
    const t = hist.t_s;
    drawPlot($("plot-sigma"), t, hist.heading_sigma_deg, {
      min: 0,
      grid: (lo, hi) => [0, 0.5, 1].map((f) => [lo + f * (hi - lo), (lo + f * (hi - lo)).toPrecision(2)]),
    });
    drawPlot($("plot-heading"), t, hist.heading_deg, {
      min: 0, max: 360, wrap: 180,
      grid: () => [[0, "0"], [90, "90"], [180, "180"], [270, "270"], [360, "360"]],
    });
    const levels = hist.base_motion.map((m) => (MOTIONS.indexOf(m) >= 0 ? MOTIONS.indexOf(m) : null));
    drawPlot($("plot-motion"), t, levels, {
      min: -0.3, max: 2.3, step: true,
      grid: () => MOTIONS.map((m, i) => [i, m]),
    });
  }

  function append(h) {
    if (h.seq < hist.seq || hist.seq === 0) {
      for (const k of ["t_s", "heading_deg", "heading_sigma_deg", "base_motion"]) hist[k] = [];
    }
    hist.seq = h.seq;
    hist.max_len = h.max_len || HOUR_S;
    for (const k of ["t_s", "heading_deg", "heading_sigma_deg", "base_motion"]) {
      const col = hist[k].concat(h[k] || []);
      hist[k] = col.length > hist.max_len ? col.slice(col.length - hist.max_len) : col;
    }
  }

  // ------------------------------------------------------------ polling
  async function getJson(url) {
    const r = await fetch(url, { cache: "no-store" });
    if (!r.ok) throw new Error(url + ": HTTP " + r.status);
    return r.json();
  }

  function show(s, h) {
    if (h.seq < hist.seq) return false;
    append(h);
    render(s);
    plots();
    badge("link", "live", "ok");
    $("updated").textContent = "updated " + new Date().toLocaleTimeString();
    if (!document.body.dataset.ready) document.body.dataset.readyMs = performance.now().toFixed(0);
    document.body.dataset.ready = "1";
    return true;
  }

  async function poll() {
    try {
      const d = await getJson("live.json?since=" + hist.seq);
      // a smaller sequence number: the daemon restarted, its history starts again
      if (!show(d.status, d.history)) {
        hist.seq = 0;
        const all = await getJson("live.json?since=0");
        show(all.status, all.history);
      }
    } catch (e) {
      badge("link", "no answer from the daemon", "bad");
    }
    setTimeout(poll, POLL_MS);
  }

  buildCard();
  // the server writes the first status and history into the page (no round trip before the
  // first drawing); the polls take over from there
  const initial = document.getElementById("initial");
  if (initial && initial.textContent.trim()) {
    const d = JSON.parse(initial.textContent);
    show(d.status, d.history);
    setTimeout(poll, POLL_MS);
  } else {
    poll();
  }
})();
