// rigd dashboard, live page: status every second (devices, motor, what runs), the live stream
// into uPlot plots (acceleration envelope, spectrum, displacement, balance, rate), the run's
// state with its countdown, the operator's prompts as buttons, alarms.
"use strict";

(function () {
  const WINDOW_S = 30; // seconds of history in the time plots
  const HEIGHT_PX = 220;
  const COLORS = ["#1f77b4", "#d62728", "#2ca02c"];
  let t0 = null; // first event's t_s: x axes count seconds from it
  let campaignId = null;
  let deadlineMs = null;
  const plots = {};

  function x(t) {
    if (t0 === null) t0 = t;
    return t - t0;
  }

  function width(el) {
    return Math.max(260, el.clientWidth - 8);
  }

  function makePlot(name, opts, series) {
    const figure = document.getElementById("plot-" + name);
    const area = figure.querySelector(".plot-area");
    const data = series.map(function () {
      return [];
    });
    const u = new uPlot(
      Object.assign({ width: width(area), height: HEIGHT_PX, legend: { show: true } }, opts),
      data,
      area
    );
    plots[name] = { u: u, data: data, figure: figure, area: area, dirty: false };
  }

  function timeOpts(yLabel, series) {
    return {
      scales: { x: { time: false } },
      axes: [{ label: "s" }, { label: yLabel }],
      series: [{ label: "t, s" }].concat(series),
    };
  }

  function setup() {
    const accelSeries = [];
    const bands = [];
    ["x", "y", "z"].forEach(function (axis, i) {
      accelSeries.push({ label: axis + " max", stroke: COLORS[i], width: 1 });
      accelSeries.push({ label: axis + " min", stroke: COLORS[i], width: 1 });
      bands.push({ series: [1 + 2 * i, 2 + 2 * i], fill: COLORS[i] + "33" });
    });
    makePlot("accel", Object.assign(timeOpts("m/s²", accelSeries), { bands: bands }), [0, 1, 2, 3, 4, 5, 6]);
    makePlot(
      "spectrum",
      {
        scales: { x: { time: false } },
        axes: [{ label: "Hz" }, { label: "m/s²" }],
        series: [{ label: "f, Hz" }, { label: "amplitude", stroke: COLORS[0], width: 1 }],
      },
      [0, 1]
    );
    makePlot("displacement", timeOpts("mm", [{ label: "amplitude, mm", stroke: COLORS[0], width: 2 }]), [0, 1]);
    makePlot("balance", timeOpts("g", [{ label: "mass, g", stroke: COLORS[2], width: 2 }]), [0, 1]);
    makePlot("rate", timeOpts("g/s", [{ label: "rate, g/s", stroke: COLORS[1], width: 2 }]), [0, 1]);
    window.addEventListener("resize", function () {
      Object.keys(plots).forEach(function (k) {
        const p = plots[k];
        p.u.setSize({ width: width(p.area), height: HEIGHT_PX });
      });
    });
    setInterval(redraw, 200);
  }

  function push(name, values) {
    const p = plots[name];
    if (!p) return;
    for (let i = 0; i < values.length; i++) p.data[i].push(values[i]);
    const newest = p.data[0][p.data[0].length - 1];
    let cut = 0;
    while (cut < p.data[0].length && p.data[0][cut] < newest - WINDOW_S) cut++;
    if (cut > 0) p.data.forEach(function (col) {
      col.splice(0, cut);
    });
    p.dirty = true;
  }

  function replace(name, columns) {
    const p = plots[name];
    if (!p) return;
    p.data = columns;
    p.dirty = true;
  }

  function redraw() {
    Object.keys(plots).forEach(function (k) {
      const p = plots[k];
      if (!p.dirty) return;
      p.dirty = false;
      p.u.setData(p.data);
      p.figure.dataset.points = String(p.data[0].length);
    });
  }

  function setCountdown(remainingS) {
    deadlineMs = typeof remainingS === "number" && isFinite(remainingS) ? Date.now() + remainingS * 1000 : null;
    tick();
  }

  function tick() {
    const el = document.getElementById("run-countdown");
    if (deadlineMs === null) {
      el.textContent = "";
      el.dataset.remainingS = "";
      return;
    }
    const left = Math.max(0, (deadlineMs - Date.now()) / 1000);
    el.textContent = Rig.duration(left) + " left";
    el.dataset.remainingS = left.toFixed(1);
  }

  function setRunState(state) {
    const el = document.getElementById("run-state");
    el.textContent = state;
    el.dataset.state = state;
    if (state !== "await-load") clearPrompts();
  }

  function setCampaign(id, runId, treatment) {
    campaignId = id === undefined ? null : id;
    const c = document.getElementById("run-campaign");
    const r = document.getElementById("run-run");
    if (campaignId !== null) {
      c.textContent = "campaign " + campaignId;
      c.href = "/campaigns/" + campaignId;
    } else {
      c.textContent = "";
      c.href = "/campaigns";
    }
    if (runId !== null && runId !== undefined) {
      r.textContent = "run " + runId;
      r.href = "/runs/" + runId;
    } else {
      r.textContent = "";
      r.href = "/runs";
    }
    if (treatment !== undefined) document.getElementById("run-treatment").textContent = treatment || "";
    ["btn-pause", "btn-pause-now", "btn-abort"].forEach(function (b) {
      document.getElementById(b).disabled = campaignId === null;
    });
  }

  function clearPrompts() {
    document.getElementById("prompts").replaceChildren();
  }

  function showPrompt(p) {
    const box = document.getElementById("prompts");
    box.replaceChildren();
    if (!p.open) return;
    const button = Rig.el("button", {
      type: "button",
      class: "prompt",
      "data-action": p.action,
      "data-campaign-id": p.campaign_id,
      text: p.label,
    });
    button.addEventListener("click", async function () {
      button.disabled = true;
      const ok = await Rig.control(p.campaign_id, p.action);
      if (ok) box.replaceChildren();
      else button.disabled = false;
    });
    box.append(Rig.el("p", { class: "prompt-text", text: p.message }), button);
  }

  function alarm(a) {
    const list = document.getElementById("alarm-list");
    list.prepend(
      Rig.el("li", { "data-severity": a.severity }, Rig.el("strong", { text: a.severity + " · " + a.source }), " " + a.message)
    );
    while (list.children.length > 50) list.lastElementChild.remove();
  }

  function onEvent(name, d) {
    switch (name) {
      case "accel":
        push("accel", [x(d.t_s), d.max_m_s2[0], d.min_m_s2[0], d.max_m_s2[1], d.min_m_s2[1], d.max_m_s2[2], d.min_m_s2[2]]);
        break;
      case "spectrum": {
        const f = d.amplitude_m_s2.map(function (_, i) {
          return i * d.resolution_hz;
        });
        replace("spectrum", [f, d.amplitude_m_s2.slice()]);
        break;
      }
      case "displacement":
        push("displacement", [x(d.t_s), d.amplitude_mm]);
        break;
      case "balance":
        push("balance", [x(d.t_s), d.mass_g]);
        break;
      case "rate":
        push("rate", [x(d.t_s), d.rate_g_per_s]);
        break;
      case "state":
        setRunState(d.state);
        setCampaign(d.campaign_id, d.run_id, d.treatment);
        setCountdown(d.remaining_s);
        break;
      case "prompt":
        showPrompt(d);
        break;
      case "alarm":
        alarm(d);
        break;
      case "lagged":
        Rig.message("the live stream fell behind (" + d.missed + " events missed): reconnecting", "error");
        break;
      default:
        break;
    }
  }

  function deviceCard(d) {
    return Rig.el(
      "article",
      { class: "device", "data-device": d.name, "data-state": d.state },
      Rig.el("h3", { text: d.name }),
      Rig.el("p", { class: "kind", text: d.kind + " · " + d.state }),
      Rig.el(
        "p",
        { class: "figures" },
        d.rate_hz !== null ? Rig.num(d.rate_hz, 1) + " Hz " : "",
        d.bandwidth_hz !== null ? "· bandwidth " + Rig.num(d.bandwidth_hz, 0) + " Hz " : "",
        d.battery_v !== null ? "· battery " + Rig.num(d.battery_v, 2) + " V" : ""
      )
    );
  }

  async function poll() {
    try {
      const s = await Rig.api("/api/status");
      document.getElementById("rig-name").textContent = s.rig;
      document.getElementById("rig-version").textContent = s.version;
      document.getElementById("devices").replaceChildren(...s.devices.map(deviceCard));
      const m = s.motor;
      const gauge = document.getElementById("motor-gauge");
      gauge.value = typeof m.achieved_rpm === "number" ? m.achieved_rpm : 0;
      gauge.dataset.achievedRpm = m.achieved_rpm === null ? "" : String(m.achieved_rpm);
      document.getElementById("motor-target-rpm").textContent = Rig.num(m.target_rpm, 0);
      document.getElementById("motor-achieved-rpm").textContent = Rig.num(m.achieved_rpm, 0);
      document.getElementById("motor-duty").textContent = Rig.num(100 * m.duty, 0);
      const run = s.running;
      if (run) {
        setRunState(run.state);
        setCampaign(run.campaign_id, run.run_id);
        if (typeof run.state_remaining_s === "number") setCountdown(run.state_remaining_s);
        if (run.state === "await-load" && run.campaign_id !== null && !document.querySelector("#prompts button")) {
          showPrompt({
            open: true,
            action: "confirm-load",
            campaign_id: run.campaign_id,
            label: "hopper loaded — confirm",
            message: "The run waits for the hopper to be loaded.",
          });
        }
      } else {
        setRunState("idle");
        setCampaign(null, null, "");
        setCountdown(null);
      }
    } catch (e) {
      Rig.fail(e);
    }
  }

  document.addEventListener("DOMContentLoaded", function () {
    setup();
    [
      ["btn-pause", "pause"],
      ["btn-pause-now", "pause-now"],
      ["btn-abort", "abort"],
    ].forEach(function (b) {
      document.getElementById(b[0]).addEventListener("click", function () {
        if (campaignId === null) return;
        if (b[1] === "abort" && !window.confirm("Abort campaign " + campaignId + " for good?")) return;
        Rig.control(campaignId, b[1]);
      });
    });
    document.addEventListener("rig-refresh", poll);
    poll();
    setInterval(poll, 1000);
    setInterval(tick, 250);
    Rig.live(onEvent);
  });
})();
