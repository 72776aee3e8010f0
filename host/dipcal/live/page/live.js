// dipcal live view: Server-Sent Events from /events, drawn in SVG and a canvas.
"use strict";
(function () {
  var NS = "http://www.w3.org/2000/svg";
  var $ = function (id) { return document.getElementById(id); };
  var n = 0, info = {}, raw = [], cal = [], MAX = 3000;

  // compass card: ticks every 10 deg, labels every 30, N E S W
  (function buildRose() {
    var rose = $("rose");
    for (var d = 0; d < 360; d += 10) {
      var a = d * Math.PI / 180, r1 = d % 30 ? 92 : 86;
      var t = document.createElementNS(NS, "line");
      t.setAttribute("x1", 100 * Math.sin(a)); t.setAttribute("y1", -100 * Math.cos(a));
      t.setAttribute("x2", r1 * Math.sin(a)); t.setAttribute("y2", -r1 * Math.cos(a));
      t.setAttribute("class", "tick"); rose.appendChild(t);
      if (d % 30 === 0) {
        var names = {0: "N", 90: "E", 180: "S", 270: "W"};
        var s = document.createElementNS(NS, "text");
        s.setAttribute("x", 72 * Math.sin(a)); s.setAttribute("y", -72 * Math.cos(a));
        s.setAttribute("class", "label" + (d === 0 ? " n" : ""));
        s.textContent = names[d] || String(d); rose.appendChild(s);
      }
    }
  })();

  // rounded first (halves up), then wrapped: 359.96 shows "0.0", never "360.0".  The rule is
  // dipcal_model.liveline.heading_round's; tests/host/test_live.py holds this one against it.
  function headingText(h) { return ((Math.round(h * 10) / 10) % 360).toFixed(1); }
  function fix(x, k) { return x === null || x === undefined ? "-" : x.toFixed(k); }

  // a gyro heading as text, and as a mark on the card where that heading lies (the lubber
  // line is the magnetometer's heading: the mark sits on it while the two agree)
  function gyroMark(textId, markId, g, h) {
    $(textId).textContent = g == null ? "-" : headingText(g);
    var show = g != null && h !== null;
    $(markId).setAttribute("visibility", show ? "visible" : "hidden");
    if (show) $(markId).setAttribute("transform", "rotate(" + (g - h) + ")");
  }

  function show(u) {
    n += 1;
    $("updates").textContent = n;
    $("t_ms").textContent = u.t_ms;
    $("heading").textContent = u.heading_deg === null ? "---" : headingText(u.heading_deg);
    if (u.heading_deg !== null) $("rose").setAttribute("transform", "rotate(" + (-u.heading_deg) + ")");
    if (u.gyro_heading_deg != null || u.gyro_raw_heading_deg != null) {
      $("gyrobox").hidden = false;
      gyroMark("gyro_heading", "gyromark", u.gyro_heading_deg, u.heading_deg);
      gyroMark("gyro_raw_heading", "gyromark_raw", u.gyro_raw_heading_deg, u.heading_deg);
    }
    $("pitch").textContent = fix(u.pitch_deg, 1);
    $("roll").textContent = fix(u.roll_deg, 1);
    // horizon: the ground line moves down when the nose goes up, and turns against the roll
    $("sky").setAttribute("transform", "rotate(" + (-u.roll_deg) + ") translate(0," + (u.pitch_deg * 2) + ")");
    $("dip").textContent = fix(u.dip_deg, 1);
    var a = Math.max(-90, Math.min(90, u.dip_deg)) * Math.PI / 180;
    // the needle points down from the horizontal by the dip, as the field does
    $("dipneedle").setAttribute("x2", 105 * Math.cos(a)); $("dipneedle").setAttribute("y2", 105 * Math.sin(a));
    $("fnorm").textContent = fix(u.f_norm, 3);
    $("bnorm").textContent = fix(u.b_norm, 3);
    var st = $("state");
    st.textContent = u.disturbed ? u.disturbance.toUpperCase() : "clean and still";
    st.className = "state " + (u.disturbed ? "bad" : "ok");
    raw.push(u.mag_raw); cal.push(u.b);
    if (raw.length > MAX) { raw.shift(); cal.shift(); }
    if (n % 3 === 0) drawProjections();
  }

  function onInfo(i) {
    info = i;
    if (i.inclination_deg !== undefined) {
      var e = parseFloat(i.inclination_deg);
      $("dipexp").textContent = e.toFixed(1);
      var a = e * Math.PI / 180;
      ["1", "2"].forEach(function (k) {
        var r = k === "1" ? 100 : 128;
        $("dipfit").setAttribute("x" + k, r * Math.cos(a)); $("dipfit").setAttribute("y" + k, r * Math.sin(a));
      });
      $("limits").textContent = "flags: | |f|-1 | > " + i.accel_norm + ", | |b|-1 | > " + i.mag_norm +
        ", |dip - fit| > " + i.dip_deg + " deg";
    }
    if (i.status) $("status").textContent = i.status;
  }

  function drawProjections() {
    var c = $("proj"), g = c.getContext("2d"), W = c.width / 3, H = c.height;
    g.clearRect(0, 0, c.width, c.height);
    // raw: centred on the middle of its own range and scaled to fit
    var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    raw.forEach(function (p) { for (var k = 0; k < 3; k++) { lo[k] = Math.min(lo[k], p[k]); hi[k] = Math.max(hi[k], p[k]); } });
    var mid = [0, 1, 2].map(function (k) { return (lo[k] + hi[k]) / 2; });
    var span = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 2 || 1;
    [[0, 1, "XY"], [0, 2, "XZ"], [1, 2, "YZ"]].forEach(function (pl, i) {
      var cx = W * i + W / 2, cy = H / 2, R = Math.min(W, H) / 2 - 14;
      g.strokeStyle = "#2e7d32"; g.lineWidth = 1.5; g.beginPath(); g.arc(cx, cy, R / 1.25, 0, 2 * Math.PI); g.stroke();
      g.fillStyle = "#9aa1ad";
      raw.forEach(function (p) { g.fillRect(cx + (p[pl[0]] - mid[pl[0]]) / span * R - 1, cy - (p[pl[1]] - mid[pl[1]]) / span * R - 1, 2, 2); });
      g.fillStyle = "#1565c0";
      cal.forEach(function (p) { g.fillRect(cx + p[pl[0]] * R / 1.25 - 1.5, cy - p[pl[1]] * R / 1.25 - 1.5, 3, 3); });
      g.fillStyle = "#1d2330"; g.font = "14px system-ui"; g.fillText(pl[2], W * i + 8, 18);
    });
  }

  var es = new EventSource("/events");
  es.onmessage = function (ev) { show(JSON.parse(ev.data)); };
  es.addEventListener("info", function (ev) { onInfo(JSON.parse(ev.data)); });
  es.onerror = function () { $("status").textContent = "disconnected (is dipcal live still running?)"; };
  es.onopen = function () { if ($("status").textContent.indexOf("connecting") === 0) $("status").textContent = "connected"; };
  window.dipcalLive = { count: function () { return n; } };
})();
