/* formationkit viewer: playback of a run, its desired formation, its communication graph and linked
 * time series.  Plain JavaScript and the 2-D canvas; no library, no network.  The page's data is made by
 * formationkit.viz.viewer.page_data; window.fkViewer exposes the state the browser tests read back. */
(function () {
  "use strict";

  var PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                 "#bcbd22", "#17becf"];
  var UP = 1, LOSSY = 2, DELAYED = 4, SCHEDULE = 8, FAULT = 16, RANGE = 32;
  var SPEEDS = [0.1, 0.25, 0.5, 1, 2, 5, 10, 20];

  function decode(o) {
    var bin = atob(o.data), n = bin.length, u8 = new Uint8Array(n);
    for (var i = 0; i < n; i++) u8[i] = bin.charCodeAt(i);
    return o.dtype === "u1" ? u8 : new Float32Array(u8.buffer);
  }

  function el(tag, attrs, parent, text) {
    var e = document.createElement(tag);
    if (attrs) for (var k in attrs) e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    if (parent) parent.appendChild(e);
    return e;
  }

  function fmt(v) {
    if (v === null || v === undefined || !isFinite(v)) return "-";
    var a = Math.abs(v);
    if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(2);
    return v.toFixed(a < 1 ? 4 : a < 100 ? 3 : 1);
  }

  function axisLabel(v, step) {       // an axis label: as many decimals as the step needs, exact zero
    if (Math.abs(v) < step * 1e-6) return "0";
    var a = Math.abs(v);
    if (a >= 1e5 || step < 1e-4) return v.toExponential(1);
    return v.toFixed(Math.max(0, Math.min(6, -Math.floor(Math.log10(step) + 1e-9))));
  }

  function niceStep(span, n) {
    var raw = span / Math.max(1, n), p = Math.pow(10, Math.floor(Math.log10(raw))), m = raw / p;
    return (m < 1.5 ? 1 : m < 3.5 ? 2 : m < 7.5 ? 5 : 10) * p;
  }

  function Viewer(root, data) {
    var self = this;
    var meta = data.meta, times = data.times, F = times.length;
    var ids = meta.agents, n = ids.length, index = {};
    ids.forEach(function (id, a) { index[id] = a; });
    var pos = decode(data.positions);
    var desired = data.desired, desiredPts = desired.kind === "none" ? null : decode(desired.points);
    var desiredK = desiredPts ? desired.points.shape[1] : 0;
    var plane = desired.plane ? decode(desired.plane) : null;
    var links = data.links, L = links.sources.length, linkStates = decode(links.states);
    var series = data.series.map(function (s) {
      return {name: s.name, title: s.title, labels: s.labels, width: s.values.shape[2], values: decode(s.values),
              mode: s.norm ? "norm" : (s.values.shape[2] > 1 ? "0" : "0")};
    });
    var state = {frame: 0, playing: false, speed: 1, simTime: times[0], trail: Math.min(5, times[F - 1] - times[0]),
                 visible: ids.map(function () { return true; }), selected: -1, showDown: true};
    var stats = {raf: 0, renders: 0, renderMs: 0, playFrames: 0, playStart: null, fps: 0, lastDrawn: null};
    var colour = ids.map(function (id) { return id === 0 ? "#111" : PALETTE[(id - 1) % PALETTE.length]; });

    // ------------------------------------------------------------------ bounds and camera
    var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    function grow(arr) {
      for (var i = 0; i < arr.length; i += 3) for (var d = 0; d < 3; d++) {
        var v = arr[i + d];
        if (isFinite(v)) { if (v < lo[d]) lo[d] = v; if (v > hi[d]) hi[d] = v; }
      }
    }
    grow(pos); if (desiredPts) grow(desiredPts);
    for (var d0 = 0; d0 < 3; d0++) if (!isFinite(lo[d0])) { lo[d0] = -1; hi[d0] = 1; }
    var centre = [0, 1, 2].map(function (d) { return (lo[d] + hi[d]) / 2; });
    var radius = Math.max(1, 0.5 * Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]));
    // formation spread about the leader, and the leader's path: follow the leader when it travels far
    // (the median over the second half of the run of the farthest agent's distance to the leader)
    var path = 0, l0 = [pos[0], pos[1], pos[2]], spreads = [];
    for (var k0 = 0; k0 < F; k0++) {
      var b = k0 * n * 3, far = 0;
      path = Math.max(path, Math.hypot(pos[b] - l0[0], pos[b + 1] - l0[1]));
      if (k0 < F / 2) continue;
      for (var a0 = 1; a0 < n; a0++) {
        var q = b + a0 * 3, dd = Math.hypot(pos[q] - pos[b], pos[q + 1] - pos[b + 1], pos[q + 2] - pos[b + 2]);
        if (isFinite(dd) && dd > far) far = dd;
      }
      spreads.push(far);
    }
    spreads.sort(function (x, y) { return x - y; });
    var spread = spreads.length ? spreads[Math.floor(spreads.length / 2)] : 1;
    // follow when the fleet fills a small part of the whole scene and its leader travels
    var follow = meta.mission !== "space-curve" && radius > 4 * Math.max(spread, 1) && path > 2 * Math.max(spread, 1);
    var cam = {mode: meta.three_d ? "3d" : "top", ortho: !meta.three_d, yaw: -0.9, pitch: 0.55, zoom: 1,
               pan: [0, 0, 0], follow: follow};

    // ------------------------------------------------------------------ DOM
    root.textContent = "";
    var head = el("div", {"class": "fk-head"}, root);
    el("span", {"class": "fk-title"}, head, meta.scenario);
    el("span", null, head, (meta.protocol ? "laws " + meta.protocol : "") + (meta.mission ? " · " + meta.mission : ""));
    el("span", {"class": "fk-status-" + meta.status}, head, meta.status +
       (meta.status !== "finished" ? ": " + meta.status_message : ""));
    var dec = meta.decimation;
    el("span", {"class": "fk-note"}, head, (dec.stride > 1 ? dec.frames + " of " + dec.saved_times +
       " saved times shown (every " + dec.stride + "th and the last)" : "all " + dec.saved_times + " saved times") + (n < dec.all_agents ? "; " + n + " of " + dec.all_agents + " agents" : ""));
    if (meta.description) el("div", {"class": "fk-note"}, root, meta.description);
    var main = el("div", {"class": "fk-main"}, root);
    var wrap = el("div", {"class": "fk-scene-wrap"}, main);
    var canvas = el("canvas", {"class": "fk-scene", "aria-label": "fleet"}, wrap);
    var hud = el("div", {"class": "fk-hud"}, wrap);
    var side = el("div", {"class": "fk-side"}, main);
    var buttons = el("div", {"class": "fk-buttons"}, side);
    var b3d = el("button", {"class": "fk-view-3d", title: "perspective 3-D view, drag to orbit"}, buttons, "3-D");
    var btop = el("button", {"class": "fk-view-top", title: "top view (X-Y)"}, buttons, "Top");
    var bortho = el("button", {"class": "fk-view-ortho", title: "orthographic projection"}, buttons, "Ortho");
    var bfollow = el("button", {"class": "fk-follow", title: "keep the leader at the centre"}, buttons, "Follow");
    var breset = el("button", {"class": "fk-reset", title: "reset zoom and pan"}, buttons, "Reset");
    var trailRow = el("label", null, side, "trail ");
    var trailIn = el("input", {type: "range", "class": "fk-trail", min: 0, max: String(Math.max(0.1, times[F - 1] - times[0])),
                               step: "any", value: String(state.trail)}, trailRow);
    var trailTxt = el("span", null, trailRow);
    var downRow = el("label", null, side);
    var downIn = el("input", {type: "checkbox", "class": "fk-down", checked: "checked"}, downRow);
    downRow.appendChild(document.createTextNode(" links that are down"));
    var legend = el("div", {"class": "fk-legend"}, side);
    meta.link_flags.forEach(function (f) {
      var i = el("i", null, legend);
      i.style.borderTopColor = f.colour;
      if (f.bit >= SCHEDULE) i.style.borderTopStyle = f.bit === RANGE ? "dotted" : "dashed";
      el("span", null, legend, f.name.replace(/_/g, " "));
    });
    var li = el("i", null, legend); li.style.borderTopColor = "#1f9d55"; li.style.borderTopWidth = "5px";
    el("span", null, legend, "from the " + meta.leader_label);
    var agentBox = el("div", {"class": "fk-agents"}, side);
    var agentRows = ids.map(function (id, a) {
      var row = el("label", {"data-row": String(id)}, agentBox);
      var box = el("input", {type: "checkbox", "data-agent": String(id), checked: "checked"}, row);
      var sw = el("span", {"class": "fk-swatch"}, row); sw.style.background = colour[a];
      var name = id === 0 ? meta.leader_label : "agent " + id;
      el("span", {"class": "fk-agent-name", "data-select": String(id)}, row,
         name + (meta.kinds[a] ? " (" + meta.kinds[a] + ")" : ""));
      box.addEventListener("change", function () { api.setVisible(id, box.checked); });
      row.addEventListener("click", function (ev) {
        if (ev.target === box) return;
        ev.preventDefault();
        api.select(state.selected === a ? null : id);
      });
      return {row: row, box: box};
    });
    var controls = el("div", {"class": "fk-controls"}, root);
    var play = el("button", {"class": "fk-play"}, controls, "Play");
    var speed = el("select", {"class": "fk-speed", title: "playback speed"}, controls);
    SPEEDS.forEach(function (s) { var o = el("option", {value: String(s)}, speed, s + "x"); if (s === 1) o.selected = true; });
    var track = el("div", {"class": "fk-track"}, controls);
    var timeline = el("canvas", {"class": "fk-timeline", title: "red: no spanning tree rooted at the leader"}, track);
    var slider = el("input", {type: "range", "class": "fk-slider", min: "0", max: String(F - 1), step: "1", value: "0",
                              "aria-label": "time"}, track);
    var timeTxt = el("span", {"class": "fk-time"}, controls);
    var seriesBox = el("div", {"class": "fk-series"}, root);

    // ------------------------------------------------------------------ projection
    var ctx = canvas.getContext("2d"), W = 0, H = 0, dpr = 1;
    function resize() {
      dpr = window.devicePixelRatio || 1;
      var r = canvas.getBoundingClientRect();
      W = Math.max(50, r.width); H = Math.max(50, r.height);
      canvas.width = Math.round(W * dpr); canvas.height = Math.round(H * dpr);
      var tr = timeline.getBoundingClientRect();
      timeline.width = Math.round(Math.max(50, tr.width) * dpr); timeline.height = Math.round(12 * dpr);
      panels.forEach(function (p) { p.resize(); });
      drawTimeline();
      render();
    }
    function target(frame) {
      if (cam.follow) {
        var b = frame * n * 3;
        return [pos[b] + cam.pan[0], pos[b + 1] + cam.pan[1], pos[b + 2] + cam.pan[2]];
      }
      return [centre[0] + cam.pan[0], centre[1] + cam.pan[1], centre[2] + cam.pan[2]];
    }
    var view = {};
    function setupView(frame) {
      var yaw = cam.mode === "top" ? 0 : cam.yaw, pitch = cam.mode === "top" ? Math.PI / 2 : cam.pitch;
      var r = cam.follow ? Math.max(1.6 * spread, 2) : radius;
      view = {c: target(frame), cy: Math.cos(yaw), sy: Math.sin(yaw), cp: Math.cos(pitch), sp: Math.sin(pitch),
              D: 3 * r, s: cam.zoom * 0.48 * Math.min(W, H) / r, ortho: cam.ortho || cam.mode === "top"};
    }
    // world -> [screen x, screen y, depth]; null behind the camera
    function project(x, y, z) {
      var v = view, px = x - v.c[0], py = y - v.c[1], pz = z - v.c[2];
      var x1 = v.cy * px + v.sy * py, y1 = -v.sy * px + v.cy * py;
      var up = v.cp * pz + v.sp * y1, depth = v.cp * y1 - v.sp * pz;
      var f = 1;
      if (!v.ortho) {
        if (v.D + depth < 0.05 * v.D) return null;
        f = v.D / (v.D + depth);
      }
      return [W / 2 + x1 * f * v.s, H / 2 - up * f * v.s, depth];
    }
    function P(arr, i) { return project(arr[i], arr[i + 1], arr[i + 2]); }

    // ------------------------------------------------------------------ scene
    function drawGrid() {
      var step = niceStep(2 * (cam.follow ? Math.max(1.6 * spread, 2) : radius) / cam.zoom, 8);
      var c = view.c, z = meta.three_d ? 0 : c[2], m = 8;
      var x0 = Math.round(c[0] / step) * step, y0 = Math.round(c[1] / step) * step;
      ctx.strokeStyle = "#e6e9ee"; ctx.lineWidth = 1;
      ctx.beginPath();
      for (var i = -m; i <= m; i++) {
        var a = project(x0 + i * step, y0 - m * step, z), b = project(x0 + i * step, y0 + m * step, z);
        if (a && b) { ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); }
        a = project(x0 - m * step, y0 + i * step, z); b = project(x0 + m * step, y0 + i * step, z);
        if (a && b) { ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); }
      }
      ctx.stroke();
      ctx.fillStyle = "#8a919c"; ctx.font = "11px sans-serif";
      ctx.fillText("grid " + axisLabel(step, step) + " m", W - 90, H - 8);
      // axes triad
      var o = [40, H - 40], axes = [[1, 0, 0, "X", "#d62728"], [0, 1, 0, "Y", "#2ca02c"], [0, 0, 1, "Z", "#1f77b4"]];
      axes.forEach(function (ax) {
        var x1 = view.cy * ax[0] + view.sy * ax[1], y1 = -view.sy * ax[0] + view.cy * ax[1];
        var up = view.cp * ax[2] + view.sp * y1;
        if (Math.hypot(x1, up) < 0.05) return;
        ctx.strokeStyle = ax[4]; ctx.beginPath(); ctx.moveTo(o[0], o[1]);
        ctx.lineTo(o[0] + 22 * x1, o[1] - 22 * up); ctx.stroke();
        ctx.fillStyle = ax[4]; ctx.fillText(ax[3], o[0] + 27 * x1 - 3, o[1] - 27 * up + 4);
      });
    }

    function drawDesired(k) {
      if (!desiredPts) return;
      var base = k * desiredK * 3;
      if (plane) {
        var pb = k * 12, pts = [];
        for (var i = 0; i < 4; i++) pts.push(P(plane, pb + 3 * i));
        if (pts.every(function (p) { return p; })) {
          ctx.fillStyle = "rgba(90, 130, 200, 0.10)"; ctx.strokeStyle = "rgba(90, 130, 200, 0.35)";
          ctx.beginPath(); ctx.moveTo(pts[0][0], pts[0][1]);
          for (i = 1; i < 4; i++) ctx.lineTo(pts[i][0], pts[i][1]);
          ctx.closePath(); ctx.fill(); ctx.stroke();
        }
      }
      ctx.save();
      ctx.setLineDash([4, 4]); ctx.strokeStyle = "#555"; ctx.lineWidth = 1.2;
      ctx.beginPath();
      var first = null;
      for (var j = 0; j <= desiredK; j++) {
        var jj = j % desiredK;
        if (desired.kind === "points" && !state.visible[index[desired.agents[jj]]]) continue;
        var p = P(desiredPts, base + 3 * jj);
        if (!p) continue;
        if (first === null) { ctx.moveTo(p[0], p[1]); first = p; } else ctx.lineTo(p[0], p[1]);
      }
      ctx.stroke();
      ctx.restore();
      if (desired.kind === "points") {
        ctx.lineWidth = 1.5;
        for (j = 0; j < desiredK; j++) {
          var a = index[desired.agents[j]];
          if (!state.visible[a]) continue;
          var dp = P(desiredPts, base + 3 * j), ap = P(pos, (k * n + a) * 3);
          if (!dp) continue;
          ctx.strokeStyle = colour[a];
          ctx.beginPath(); ctx.arc(dp[0], dp[1], n > 60 ? 2.5 : 6, 0, 2 * Math.PI); ctx.stroke();
          if (ap && a === state.selected) {
            ctx.setLineDash([2, 3]); ctx.beginPath(); ctx.moveTo(ap[0], ap[1]); ctx.lineTo(dp[0], dp[1]); ctx.stroke();
            ctx.setLineDash([]);
          }
        }
      }
    }

    function linkStyle(s) {
      if (s & UP) {
        if (s & LOSSY) return ["#e69500", []];
        if (s & DELAYED) return ["#8e44ad", []];
        return ["#1f9d55", []];
      }
      if (s & FAULT) return ["#d62728", [6, 4]];
      if (s & RANGE) return ["#c7c7c7", [2, 3]];
      return ["#9aa0a6", [5, 4]];
    }

    // Links, trails and markers are stroked in batches of one style (one canvas call per colour, not per
    // agent), which is what keeps a 1000-agent fleet playable.
    function drawLinks(k, screen) {
      var base = k * L, arrows = L <= 2000, batches = {};
      for (var l = 0; l < L; l++) {
        var s = linkStates[base + l];
        if (!s || (!(s & UP) && !state.showDown)) continue;
        var a = index[links.sources[l]], b = index[links.targets[l]];
        if (!state.visible[a] || !state.visible[b]) continue;
        var p = screen[a], q = screen[b];
        if (!p || !q) continue;
        var hl = state.selected >= 0 && (a === state.selected || b === state.selected);
        var key = linkKey(s) + (links.sources[l] === 0 ? "L" : "") + (hl ? "H" : "");
        (batches[key] = batches[key] || {s: s, leader: links.sources[l] === 0, hl: hl, segs: []}).segs.push(p, q);
      }
      Object.keys(batches).forEach(function (key) {
        var bt = batches[key], st = linkStyle(bt.s), segs = bt.segs, i;
        ctx.strokeStyle = st[0]; ctx.setLineDash(st[1]);
        ctx.globalAlpha = (bt.s & UP) ? 0.9 : 0.55;
        ctx.lineWidth = (bt.leader ? 3.5 : 1.4) + (bt.hl ? 1.5 : 0);
        ctx.beginPath();
        for (i = 0; i < segs.length; i += 2) { ctx.moveTo(segs[i][0], segs[i][1]); ctx.lineTo(segs[i + 1][0], segs[i + 1][1]); }
        ctx.stroke();
        if (!arrows || !(bt.s & UP)) return;
        ctx.setLineDash([]); ctx.fillStyle = st[0];
        ctx.beginPath();
        for (i = 0; i < segs.length; i += 2) {
          var p = segs[i], q = segs[i + 1], dx = q[0] - p[0], dy = q[1] - p[1], len = Math.hypot(dx, dy);
          if (len <= 18) continue;
          var ux = dx / len, uy = dy / len, tx = q[0] - ux * 9, ty = q[1] - uy * 9;
          ctx.moveTo(tx, ty); ctx.lineTo(tx - ux * 8 - uy * 4, ty - uy * 8 + ux * 4);
          ctx.lineTo(tx - ux * 8 + uy * 4, ty - uy * 8 - ux * 4); ctx.closePath();
        }
        ctx.fill();
      });
      ctx.globalAlpha = 1; ctx.setLineDash([]);
    }

    function linkKey(s) {
      if (s & UP) return s & LOSSY ? "l" : s & DELAYED ? "d" : "u";
      return s & FAULT ? "f" : s & RANGE ? "r" : "s";
    }

    // agents grouped by colour, the selected one apart (drawn last, opaque)
    function byColour() {
      var groups = {};
      for (var a = 0; a < n; a++) {
        if (!state.visible[a] || a === state.selected) continue;
        (groups[colour[a]] = groups[colour[a]] || []).push(a);
      }
      var out = Object.keys(groups).map(function (c) { return {colour: c, agents: groups[c], chosen: false}; });
      if (state.selected >= 0 && state.visible[state.selected]) {
        out.push({colour: colour[state.selected], agents: [state.selected], chosen: true});
      }
      return out;
    }

    function drawTrails(k) {
      if (state.trail <= 0) return;
      var t0 = times[k] - state.trail, start = k;
      while (start > 0 && times[start - 1] >= t0) start--;
      if (start === k) return;
      ctx.lineWidth = n > 60 ? 0.8 : 1.3;
      byColour().forEach(function (g) {
        ctx.strokeStyle = g.colour;
        ctx.globalAlpha = state.selected < 0 || g.chosen ? 0.7 : 0.25;
        ctx.beginPath();
        g.agents.forEach(function (a) {
          var pen = false;
          for (var j = start; j <= k; j++) {
            var p = P(pos, (j * n + a) * 3);
            if (!p) { pen = false; continue; }
            if (pen) ctx.lineTo(p[0], p[1]); else { ctx.moveTo(p[0], p[1]); pen = true; }
          }
        });
        ctx.stroke();
      });
      ctx.globalAlpha = 1;
    }

    function marker(p, r, leader) {
      if (leader) {
        for (var m = 0; m < 10; m++) {
          var ang = -Math.PI / 2 + m * Math.PI / 5, rr = m % 2 ? r * 0.45 : r;
          if (m === 0) ctx.moveTo(p[0] + rr * Math.cos(ang), p[1] + rr * Math.sin(ang));
          else ctx.lineTo(p[0] + rr * Math.cos(ang), p[1] + rr * Math.sin(ang));
        }
        ctx.closePath();
      } else {
        ctx.moveTo(p[0] + r, p[1]);
        ctx.arc(p[0], p[1], r, 0, 2 * Math.PI);
      }
    }

    function drawAgents(k, screen) {
      var drawn = [], small = n > 60, labels = n <= 40, r = small ? 2.5 : 5.5, rl = small ? 5 : 8;
      ctx.font = "11px sans-serif"; ctx.strokeStyle = "#fff"; ctx.lineWidth = 1;
      byColour().forEach(function (g) {
        ctx.fillStyle = g.colour;
        ctx.beginPath();
        g.agents.forEach(function (a) { if (screen[a]) marker(screen[a], ids[a] === 0 ? rl : r, ids[a] === 0); });
        ctx.fill(); ctx.stroke();
      });
      for (var a = 0; a < n; a++) {
        var p = screen[a], i = (k * n + a) * 3;
        if (!state.visible[a] || !p) continue;
        var ra = ids[a] === 0 ? rl : r;
        if (a === state.selected) {
          ctx.strokeStyle = "#111"; ctx.lineWidth = 2;
          ctx.beginPath(); ctx.arc(p[0], p[1], ra + 5, 0, 2 * Math.PI); ctx.stroke();
        }
        if (labels || a === state.selected) {
          ctx.fillStyle = "#333"; ctx.fillText(String(ids[a]), p[0] + ra + 2, p[1] - ra);
        }
        drawn.push({id: ids[a], x: pos[i], y: pos[i + 1], z: pos[i + 2], sx: p[0], sy: p[1]});
      }
      return drawn;
    }

    function linkSummary(k) {
      var base = k * L, up = 0, down = 0;
      for (var l = 0; l < L; l++) { var s = linkStates[base + l]; if (s & UP) up++; else if (s) down++; }
      return up + " links up" + (down ? ", " + down + " down" : "");
    }

    function cutOffAt(t) {
      for (var i = 0; i < data.intervals.length; i++) {
        var iv = data.intervals[i];
        if (t >= iv.start && (iv.end === null || t < iv.end)) return iv;
      }
      return null;
    }

    function render() {
      if (!W) return;
      var started = performance.now(), k = state.frame;
      ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
      ctx.clearRect(0, 0, W, H);
      setupView(k);
      drawGrid();
      drawDesired(k);
      var screen = new Array(n);
      for (var a = 0; a < n; a++) screen[a] = P(pos, (k * n + a) * 3);
      drawLinks(k, screen);
      drawTrails(k);
      var drawn = drawAgents(k, screen);
      var cut = cutOffAt(times[k]);
      hud.textContent = "t = " + times[k].toFixed(2) + " s   frame " + (k + 1) + "/" + F + "\n" +
        (L ? linkSummary(k) : "") + (links.delay && links.delay[k] > 0 ? ", messages " + fmt(links.delay[k]) +
        " s late" : "") + (cut ? "\nno spanning tree: " + cut.cut_off.join(", ") + " cut off" : "") +
        (state.selected >= 0 ? "\n" + describe(state.selected, k) : "");
      stats.lastDrawn = {frame: k, time: times[k], agents: drawn};
      stats.renders++;
      slider.value = String(k);
      timeTxt.textContent = times[k].toFixed(2) + " / " + times[F - 1].toFixed(2) + " s";
      panels.forEach(function (p) { p.cursor(k); });
      stats.renderMs += performance.now() - started;
    }

    function describe(a, k) {
      var i = (k * n + a) * 3, id = ids[a];
      return (id === 0 ? meta.leader_label : "agent " + id) + ": (" + fmt(pos[i]) + ", " + fmt(pos[i + 1]) + ", " +
        fmt(pos[i + 2]) + ") m";
    }

    // ------------------------------------------------------------------ timeline and series
    function drawTimeline() {
      var c = timeline.getContext("2d"), w = timeline.width / dpr, h = 12;
      c.setTransform(dpr, 0, 0, dpr, 0, 0); c.clearRect(0, 0, w, h);
      c.fillStyle = "#eef1f5"; c.fillRect(0, 3, w, 6);
      var t0 = times[0], t1 = times[F - 1], span = Math.max(t1 - t0, 1e-9);
      c.fillStyle = "#d62728";
      data.intervals.forEach(function (iv) {
        var e = iv.end === null ? t1 : iv.end;
        c.fillRect((iv.start - t0) / span * w, 1, Math.max(2, (e - iv.start) / span * w), 10);
      });
      c.fillStyle = "#333";
      data.marks.forEach(function (m) { c.fillRect((m.time - t0) / span * w - 1, 0, 2, 12); });
    }
    timeline.addEventListener("click", function (ev) {
      var r = timeline.getBoundingClientRect();
      api.setTime(times[0] + (ev.clientX - r.left) / r.width * (times[F - 1] - times[0]));
    });

    function Panel(s) {
      var p = this, box = el("div", {"class": "fk-panel", "data-series": s.name}, seriesBox);
      var ph = el("div", {"class": "fk-panel-head"}, box);
      el("span", {title: s.title}, ph, s.title);
      var readout = el("span", {"class": "fk-readout"}, ph);
      var sel = null;
      if (s.width > 1) {
        sel = el("select", {"class": "fk-component"}, ph);
        el("option", {value: "norm"}, sel, "norm");
        s.labels.forEach(function (lab, c) { el("option", {value: String(c)}, sel, lab); });
        sel.value = s.mode;
        sel.addEventListener("change", function () { s.mode = sel.value; p.rebuild(); p.cursor(state.frame); });
      }
      var cv = el("canvas", null, box), layer = document.createElement("canvas");
      var pw = 0, phh = 0, x0 = 48, y0 = 6, lo = 0, hi = 1, t0 = times[0], t1 = times[F - 1];
      function value(k, a) {
        var w = s.width, i = (k * n + a) * w;
        if (s.mode === "norm") {
          var acc = 0;
          for (var c = 0; c < w; c++) { var v = s.values[i + c]; acc += v * v; }
          return Math.sqrt(acc);
        }
        return s.values[i + Number(s.mode)];
      }
      function X(t) { return x0 + (t - t0) / Math.max(t1 - t0, 1e-9) * (pw - x0 - 6); }
      function Y(v) { return y0 + (hi - v) / (hi - lo) * (phh - y0 - 16); }
      p.resize = function () {
        var r = cv.getBoundingClientRect();
        pw = Math.max(100, r.width); phh = Math.max(60, r.height);
        cv.width = layer.width = Math.round(pw * dpr); cv.height = layer.height = Math.round(phh * dpr);
        p.rebuild();
      };
      p.rebuild = function () {
        lo = Infinity; hi = -Infinity;
        for (var a = 0; a < n; a++) {
          if (!state.visible[a]) continue;
          for (var k = 0; k < F; k++) { var v = value(k, a); if (isFinite(v)) { if (v < lo) lo = v; if (v > hi) hi = v; } }
        }
        if (!isFinite(lo)) { lo = 0; hi = 1; }
        if (hi - lo < 1e-12) { hi += 0.5 * (Math.abs(hi) || 1); lo -= 0.5 * (Math.abs(lo) || 1); }
        var pad = 0.05 * (hi - lo); lo -= pad; hi += pad;
        var c = layer.getContext("2d");
        c.setTransform(dpr, 0, 0, dpr, 0, 0); c.clearRect(0, 0, pw, phh);
        c.fillStyle = "rgba(214, 39, 40, 0.10)";
        data.intervals.forEach(function (iv) {
          var e = iv.end === null ? t1 : iv.end;
          c.fillRect(X(iv.start), y0, X(e) - X(iv.start), phh - y0 - 16);
        });
        c.strokeStyle = "#e6e9ee"; c.fillStyle = "#6b7380"; c.font = "10px sans-serif"; c.lineWidth = 1;
        var ys = niceStep(hi - lo, 4);
        for (var g = Math.ceil(lo / ys) * ys; g <= hi; g += ys) {
          c.beginPath(); c.moveTo(x0, Y(g)); c.lineTo(pw - 6, Y(g)); c.stroke(); c.fillText(axisLabel(g, ys), 2, Y(g) + 3);
        }
        var xs = niceStep(t1 - t0, 8);
        for (var tg = Math.ceil(t0 / xs) * xs; tg <= t1 + 1e-9; tg += xs) {
          var lab = axisLabel(tg, xs);
          c.fillText(lab, Math.min(X(tg) - 6, pw - 6 - 6 * lab.length), phh - 4);
        }
        c.strokeStyle = "#444"; c.setLineDash([3, 3]);
        data.marks.forEach(function (m) { c.beginPath(); c.moveTo(X(m.time), y0); c.lineTo(X(m.time), phh - 16); c.stroke(); });
        c.setLineDash([]);
        var order = [];
        for (a = 0; a < n; a++) if (state.visible[a] && a !== state.selected) order.push(a);
        if (state.selected >= 0 && state.visible[state.selected]) order.push(state.selected);
        order.forEach(function (a) {
          var chosen = a === state.selected;
          c.strokeStyle = colour[a]; c.lineWidth = chosen ? 2.5 : (n > 60 ? 0.6 : 1.1);
          c.globalAlpha = state.selected < 0 || chosen ? 0.9 : 0.25;
          c.beginPath();
          var pen = false;
          for (var k = 0; k < F; k++) {
            var v = value(k, a);
            if (!isFinite(v)) { pen = false; continue; }
            if (pen) c.lineTo(X(times[k]), Y(v)); else { c.moveTo(X(times[k]), Y(v)); pen = true; }
          }
          c.stroke();
        });
        c.globalAlpha = 1;
      };
      p.cursor = function (k) {
        var c = cv.getContext("2d");
        c.setTransform(1, 0, 0, 1, 0, 0); c.clearRect(0, 0, cv.width, cv.height); c.drawImage(layer, 0, 0);
        c.setTransform(dpr, 0, 0, dpr, 0, 0);
        var x = X(times[k]);
        c.strokeStyle = "#111"; c.lineWidth = 1; c.beginPath(); c.moveTo(x, y0); c.lineTo(x, phh - 16); c.stroke();
        if (state.selected >= 0) {
          var v = value(k, state.selected);
          if (isFinite(v)) {
            c.fillStyle = colour[state.selected]; c.beginPath(); c.arc(x, Y(v), 3.5, 0, 2 * Math.PI); c.fill();
          }
          readout.textContent = (ids[state.selected] === 0 ? meta.leader_label : "agent " + ids[state.selected]) +
            ": " + fmt(v);
        } else readout.textContent = "";
      };
      cv.addEventListener("click", function (ev) {
        var r = cv.getBoundingClientRect(), x = ev.clientX - r.left;
        api.setTime(t0 + (x - x0) / (pw - x0 - 6) * (t1 - t0));
      });
    }
    var panels = series.map(function (s) { return new Panel(s); });

    // ------------------------------------------------------------------ interaction
    var drag = null;
    canvas.addEventListener("pointerdown", function (ev) {
      drag = {x: ev.clientX, y: ev.clientY, moved: false, pan: ev.shiftKey || cam.mode === "top"};
      canvas.setPointerCapture(ev.pointerId);
    });
    canvas.addEventListener("pointermove", function (ev) {
      if (!drag) return;
      var dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
      if (Math.abs(dx) + Math.abs(dy) > 2) drag.moved = true;
      if (!drag.moved) return;
      drag.x = ev.clientX; drag.y = ev.clientY;
      if (drag.pan) {
        var s = view.s || 1, ux = dx / s, uy = dy / s;
        cam.pan[0] -= view.cy * ux - view.sy * uy * view.sp;
        cam.pan[1] -= view.sy * ux + view.cy * uy * view.sp;
        cam.pan[2] += uy * view.cp;
      } else {
        cam.yaw -= dx * 0.01;
        cam.pitch = Math.max(-1.5, Math.min(Math.PI / 2, cam.pitch + dy * 0.01));
      }
      render();
    });
    canvas.addEventListener("pointerup", function (ev) {
      var was = drag; drag = null;
      if (was && !was.moved) pick(ev);
    });
    canvas.addEventListener("wheel", function (ev) {
      ev.preventDefault();
      cam.zoom *= Math.exp(-ev.deltaY * 0.0015);
      render();
    }, {passive: false});
    function pick(ev) {
      var r = canvas.getBoundingClientRect(), x = ev.clientX - r.left, y = ev.clientY - r.top, best = null, bd = 12;
      (stats.lastDrawn ? stats.lastDrawn.agents : []).forEach(function (d) {
        var dist = Math.hypot(d.sx - x, d.sy - y);
        if (dist < bd) { bd = dist; best = d.id; }
      });
      api.select(best);
    }
    function refreshButtons() {
      b3d.classList.toggle("fk-on", cam.mode === "3d"); btop.classList.toggle("fk-on", cam.mode === "top");
      bortho.classList.toggle("fk-on", cam.ortho || cam.mode === "top"); bfollow.classList.toggle("fk-on", cam.follow);
    }
    function setFollow(on) { cam.follow = !!on; cam.pan = [0, 0, 0]; refreshButtons(); render(); }
    b3d.addEventListener("click", function () { api.setView("3d", cam.ortho); });
    btop.addEventListener("click", function () { api.setView("top"); });
    bortho.addEventListener("click", function () { api.setView(cam.mode, !cam.ortho); });
    bfollow.addEventListener("click", function () { setFollow(!cam.follow); });
    breset.addEventListener("click", function () { cam.zoom = 1; cam.pan = [0, 0, 0]; render(); });
    trailIn.addEventListener("input", function () { state.trail = Number(trailIn.value); trailTxt.textContent = fmt(state.trail) + " s"; render(); });
    trailTxt.textContent = fmt(state.trail) + " s";
    downIn.addEventListener("change", function () { state.showDown = downIn.checked; render(); });
    slider.addEventListener("input", function () { api.pause(); api.setFrame(Number(slider.value)); });
    play.addEventListener("click", function () { if (state.playing) api.pause(); else api.play(); });
    speed.addEventListener("change", function () { state.speed = Number(speed.value); });
    window.addEventListener("resize", resize);
    // keys: space plays or pauses, arrows step one kept frame (ten with shift), Home / End jump
    root.tabIndex = 0;
    root.addEventListener("keydown", function (ev) {
      var tag = ev.target && ev.target.tagName;
      if (tag === "INPUT" || tag === "SELECT" || tag === "BUTTON") return;
      var step = ev.shiftKey ? 10 : 1;
      if (ev.key === " ") { if (state.playing) api.pause(); else api.play(); }
      else if (ev.key === "ArrowRight") { api.pause(); api.setFrame(state.frame + step); }
      else if (ev.key === "ArrowLeft") { api.pause(); api.setFrame(state.frame - step); }
      else if (ev.key === "Home") { api.pause(); api.setFrame(0); }
      else if (ev.key === "End") { api.pause(); api.setFrame(F - 1); }
      else return;
      ev.preventDefault();
    });

    function frameAt(t) {           // the last kept frame at or before t
      var lo = 0, hi = F - 1;
      if (t <= times[0]) return 0;
      if (t >= times[F - 1]) return F - 1;
      while (lo < hi) { var mid = (lo + hi + 1) >> 1; if (times[mid] <= t) lo = mid; else hi = mid - 1; }
      return lo;
    }
    var last = null;
    function tick(ts) {
      stats.raf++;
      if (state.playing) {
        if (last !== null) state.simTime += (ts - last) / 1000 * state.speed;
        if (state.simTime >= times[F - 1]) { state.simTime = times[F - 1]; state.frame = F - 1; render(); api.pause(); }
        else { state.frame = frameAt(state.simTime); render(); stats.playFrames++; }
        if (stats.playStart !== null && ts > stats.playStart) stats.fps = 1000 * stats.playFrames / (ts - stats.playStart);
        if (stats.playStart === null) stats.playStart = ts;
      }
      last = ts;
      window.requestAnimationFrame(tick);
    }

    // ------------------------------------------------------------------ API (read back by the tests)
    var api = {
      info: function () {
        return {scenario: meta.scenario, frames: F, agents: ids.slice(), three_d: meta.three_d, links: L,
                series: series.map(function (s) { return s.name; }), decimation: meta.decimation,
                view: {mode: cam.mode, ortho: cam.ortho || cam.mode === "top", follow: cam.follow}};
      },
      times: function () { return times.slice(); },
      frame: function () { return state.frame; },
      time: function () { return times[state.frame]; },
      setFrame: function (k) {
        state.frame = Math.max(0, Math.min(F - 1, Math.round(k))); state.simTime = times[state.frame]; render();
        return state.frame;
      },
      setTime: function (t) { return api.setFrame(frameAt(t)); },
      positions: function () {
        var out = [];
        for (var a = 0; a < n; a++) { var i = (state.frame * n + a) * 3; out.push([pos[i], pos[i + 1], pos[i + 2]]); }
        return out;
      },
      drawn: function () { return JSON.parse(JSON.stringify(stats.lastDrawn)); },
      linksAt: function () {
        var out = [];
        for (var l = 0; l < L; l++) out.push({source: links.sources[l], target: links.targets[l],
                                             state: linkStates[state.frame * L + l]});
        return out;
      },
      setVisible: function (id, on) {
        var a = index[id]; if (a === undefined) return false;
        state.visible[a] = !!on; agentRows[a].box.checked = !!on;
        panels.forEach(function (p) { p.rebuild(); }); render(); return true;
      },
      visible: function (id) { return state.visible[index[id]]; },
      select: function (id) {
        state.selected = id === null || id === undefined || index[id] === undefined ? -1 : index[id];
        agentRows.forEach(function (r, a) { r.row.classList.toggle("fk-selected", a === state.selected); });
        panels.forEach(function (p) { p.rebuild(); }); render();
        return state.selected >= 0 ? ids[state.selected] : null;
      },
      selected: function () { return state.selected >= 0 ? ids[state.selected] : null; },
      play: function () {
        if (state.frame >= F - 1) api.setFrame(0);
        state.playing = true; state.simTime = times[state.frame]; last = null;
        stats.playFrames = 0; stats.playStart = null; stats.fps = 0; play.textContent = "Pause";
      },
      pause: function () { state.playing = false; play.textContent = "Play"; },
      playing: function () { return state.playing; },
      setSpeed: function (s) { state.speed = Number(s); speed.value = String(s); },
      setView: function (mode, ortho) {
        cam.mode = mode === "top" ? "top" : "3d";
        if (ortho !== undefined) cam.ortho = !!ortho;
        refreshButtons(); render();
      },
      setFollow: function (on) { setFollow(on); },
      stats: function () {
        return {raf: stats.raf, renders: stats.renders, playFrames: stats.playFrames, fps: stats.fps,
                meanRenderMs: stats.renders ? stats.renderMs / stats.renders : 0};
      }
    };
    self.api = api;
    refreshButtons();
    resize();
    window.requestAnimationFrame(tick);
  }

  window.FKViewer = {
    mount: function (root, data) {
      var v = new Viewer(root, data);
      if (!window.fkViewer) window.fkViewer = v.api;
      root.fkViewer = v.api;
      return v.api;
    }
  };
})();
