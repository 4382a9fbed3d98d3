// rigd dashboard, campaign page: plan and order, progress and ETA, the runs with their flags,
// the statistics (strip plot with mean and 95 % CI, Tukey letters, ANOVA, Tukey HSD) and the
// control buttons.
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
      load();
    });
    load();
    setInterval(load, 2000);
  });
})();
