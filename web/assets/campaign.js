// rigd dashboard, campaign page: plan and order, progress and ETA, the runs with their flags,
// the statistics (strip plot with mean and 95 % CI, Tukey letters, ANOVA, Tukey HSD), the
// digital twin's predictions against the bench, and the control buttons.
"use strict";

(function () {
  const main = document.getElementById("campaign");
  const id = main.dataset.campaignId;
  let lastKey = null;

  // Which actions each stored status allows.
  const ALLOWED = {
    running: ["pause", "pause-now", "abort", "confirm-load"],
    paused: ["resume", "abort"],
    interrupted: ["resume", "abort"],
    completed: [],
    aborted: [],
  };

  function td(text, cls) {
    return Rig.el("td", { text: text, class: cls });
  }

  function renderDetail(c) {
    document.getElementById("campaign-name").textContent = c.name;
    const st = document.getElementById("campaign-status");
    st.textContent = c.status;
    st.dataset.status = c.status;
    const prog = document.getElementById("campaign-progress");
    prog.max = Math.max(1, c.planned);
    prog.value = c.completed;
    document.getElementById("campaign-counts").textContent =
      c.completed + " / " + c.planned + " done · " + c.valid + " valid · " + c.flagged + " flagged";
    const eta = document.getElementById("campaign-eta");
    eta.textContent = c.eta_s === null ? "–" : Rig.duration(c.eta_s);
    eta.dataset.etaS = c.eta_s === null ? "" : String(c.eta_s);
    const allowed = ALLOWED[c.status] || [];
    main.querySelectorAll(".actions button[data-action]").forEach(function (b) {
      b.disabled = allowed.indexOf(b.dataset.action) < 0;
    });
    const done = {};
    c.runs.forEach(function (r) {
      if (r.status === "completed" && r.flagged === false) done[r.position] = true;
    });
    document.querySelector("#order-table tbody").replaceChildren(
      ...c.order.map(function (p) {
        return Rig.el(
          "tr",
          { "data-position": p.position },
          td(String(p.position + 1)),
          td(p.treatment),
          td(String(p.replicate)),
          td(done[p.position] ? "✓" : "")
        );
      })
    );
    document.querySelector("#runs-table tbody").replaceChildren(
      ...c.runs.map(function (r) {
        const flags = r.flag_reasons && r.flag_reasons.length ? r.flag_reasons.join("; ") : "";
        return Rig.el(
          "tr",
          {
            "data-run-id": r.id,
            "data-status": r.status,
            "data-flagged": r.flagged ? "true" : "false",
            class: r.flagged ? "flagged" : null,
          },
          Rig.el("td", {}, Rig.el("a", { href: "/runs/" + r.id, text: String(r.id) })),
          td(String(r.position + 1)),
          td(r.treatment),
          td(String(r.replicate)),
          td(String(r.attempt)),
          td(r.status === "completed" && r.flagged ? "flagged" : r.status, "status"),
          td(Rig.num(r.mass_g, 2), "num"),
          td(flags, "flags")
        );
      })
    );
  }

  function renderStats(s) {
    const letters = s.letters || {};
    document.querySelector("#stats-groups tbody").replaceChildren(
      ...(s.groups || []).map(function (g) {
        return Rig.el(
          "tr",
          { "data-treatment": g.name },
          td(g.name),
          td(String(g.n), "num"),
          td(Rig.num(g.mean, 3), "num"),
          td(Rig.num(g.sd, 3), "num"),
          td(Rig.num(g.ci95[0], 3) + " – " + Rig.num(g.ci95[1], 3), "num"),
          td(Rig.num(g.cv_percent, 3), "num"),
          td(letters[g.name] || "", "letters")
        );
      })
    );
    const a = s.anova;
    const anova = document.querySelector("#stats-anova tbody");
    if (a) {
      anova.replaceChildren(
        Rig.el("tr", { "data-source": "between" }, td("between treatments"), td(Rig.num(a.ss_between, 3), "num"), td(String(a.df_between), "num"), td(Rig.num(a.ms_between, 3), "num"), td(Rig.num(a.f, 2), "num"), td(Rig.p(a.p), "num")),
        Rig.el("tr", { "data-source": "within" }, td("within (error)"), td(Rig.num(a.ss_within, 3), "num"), td(String(a.df_within), "num"), td(Rig.num(a.ms_within, 3), "num"), td(""), td("")),
        Rig.el("tr", { "data-source": "total" }, td("total"), td(Rig.num(a.ss_total, 3), "num"), td(String(a.df_total), "num"), td(""), td(""), td(""))
      );
    } else {
      anova.replaceChildren();
    }
    document.querySelector("#stats-tukey tbody").replaceChildren(
      ...(s.tukey || []).map(function (t) {
        return Rig.el(
          "tr",
          { "data-pair": t.a + " − " + t.b },
          td(t.a + " − " + t.b),
          td(Rig.num(t.diff, 3), "num"),
          td(Rig.num(t.lower, 3) + " – " + Rig.num(t.upper, 3), "num"),
          td(Rig.p(t.p), "num")
        );
      })
    );
    const undefinedStats = (s.undefined || []).map(function (u) {
      return u.key + ": " + u.reason;
    });
    document.getElementById("stats-note").textContent = undefinedStats.join("; ");
  }

  // The twin: asked on every refresh until it has nothing more to say (no twin running
  // here, or finished) for the campaign as it stands.
  let twinKey = null;

  function twinJobLine(j) {
    if (j.state === "running") {
      return j.treatment + ": " + j.phase + " " + Rig.num(j.phase_t_s) + " s (" + Rig.num(100 * j.fraction, 0) + " %)";
    }
    return j.treatment + ": " + j.state + (j.error ? " (" + j.error + ")" : "");
  }

  function renderTwin(t) {
    const box = document.getElementById("twin");
    const rows = (t.treatments || []).filter(function (x) {
      return x.twin;
    });
    const a = t.alongside;
    box.dataset.state = a && !a.finished ? "running" : rows.length ? "ready" : "none";
    const parts = [];
    if (a) {
      const jobs = (a.jobs || []).map(twinJobLine).join(", ");
      parts.push((a.finished ? "the twin has finished" : "the twin runs alongside") + (jobs ? " (its runs here: " + jobs + ")" : ""));
      if (a.error) parts.push(a.error);
    } else if (!rows.length) {
      parts.push("no twin prediction for this campaign (start one with the twin to get them)");
    }
    (t.failures || []).forEach(function (f) {
      parts.push("failed: " + f);
    });
    document.getElementById("twin-status").textContent = parts.join(" · ");
    document.querySelector("#twin-table tbody").replaceChildren(
      ...(t.treatments || []).map(function (x) {
        const b = x.bench;
        const bench = b ? Rig.num(b.mean_g, 2) + (b.sd_g === null ? "" : " ± " + Rig.num(b.sd_g, 2)) + " (" + b.n + ")" : "no valid run";
        const ci = b && b.ci95_g ? Rig.num(b.ci95_g[0], 2) + " – " + Rig.num(b.ci95_g[1], 2) : "–";
        const twin = x.twin ? Rig.num(x.twin.predicted_mass_g, 2) : "not yet";
        let diff = "–";
        const d = x.twin ? x.twin.duration_s : null;
        if (b && d !== null && Math.abs(d - b.collect_s) > 0.01 * b.collect_s) {
          // Masses over different times do not compare (a smoke-size twin): say so.
          diff = "not over the same time (" + Rig.num(d) + " s against " + Rig.num(b.collect_s) + " s): compare the rates";
        } else if (x.difference_g !== null && b && b.mean_g) {
          diff = (x.difference_g >= 0 ? "+" : "") + Rig.num(x.difference_g, 2) + " g (" + Rig.num((100 * x.difference_g) / b.mean_g) + " %)";
          if (x.inside_ci !== null) diff += x.inside_ci ? ", inside the CI" : ", outside the CI";
        }
        return Rig.el(
          "tr",
          { "data-treatment": x.treatment },
          td(x.treatment),
          td(bench),
          td(ci),
          td(twin, "twin-predicted"),
          td(diff, "twin-difference"),
          td(x.twin ? String(x.twin.id) + (x.twin_runs > 1 ? " (latest of " + x.twin_runs + ")" : "") : "")
        );
      })
    );
    return a && !a.finished;
  }

  async function loadTwin(key) {
    if (twinKey === key) return;
    try {
      const running = renderTwin(await Rig.api("/api/campaigns/" + id + "/twin"));
      twinKey = running ? null : key;
    } catch (e) {
      document.getElementById("twin").dataset.state = "none";
      document.getElementById("twin-status").textContent = "twin: " + e.message;
    }
  }

  async function load() {
    let c;
    try {
      c = await Rig.api("/api/campaigns/" + id);
    } catch (e) {
      Rig.fail(e);
      return;
    }
    renderDetail(c);
    const key = c.status + ":" + c.completed + ":" + c.runs.length;
    await loadTwin(key);
    if (key === lastKey) return;
    lastKey = key;
    const box = document.getElementById("stats");
    // The statistics need two treatments, each with two valid runs: ask only then (a 422 is
    // no error of the page's).
    const valid = {};
    c.runs.forEach(function (r) {
      if (r.status === "completed" && r.flagged === false) valid[r.treatment] = (valid[r.treatment] || 0) + 1;
    });
    const counts = Object.keys(valid).map(function (t) {
      return valid[t];
    });
    if (counts.length < 2 || counts.some(function (n) {
      return n < 2;
    })) {
      box.dataset.state = "unavailable";
      document.getElementById("stats-note").textContent = "statistics: once two treatments have two valid runs each";
      Rig.loadPlot(document.getElementById("plot-masses"));
      return;
    }
    try {
      renderStats(await Rig.api("/api/campaigns/" + id + "/stats"));
      box.dataset.state = "ready";
    } catch (e) {
      box.dataset.state = "unavailable";
      document.getElementById("stats-note").textContent = "statistics: " + e.message;
    }
    Rig.loadPlot(document.getElementById("plot-masses"));
  }

  document.addEventListener("DOMContentLoaded", function () {
    main.querySelectorAll(".actions button[data-action]").forEach(function (b) {
      b.addEventListener("click", async function () {
        if (b.dataset.action === "abort" && !window.confirm("Abort campaign " + id + " for good?")) return;
        await Rig.control(id, b.dataset.action);
        load();
      });
    });
    document.addEventListener("rig-refresh", function () {
      lastKey = null;
      twinKey = null;
      load();
    });
    load();
    setInterval(load, 2000);
  });
})();
