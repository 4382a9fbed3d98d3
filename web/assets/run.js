// rigd dashboard, run page: the run's record and transitions, its plots (acceleration excerpt,
// spectrum, balance, rate curve; SVG drawn on the server), the capture download and the
// campaign's CSV export.
"use strict";

(function () {
  const main = document.getElementById("run");
  const id = main.dataset.runId;

  function cell(v) {
    if (v === null || v === undefined) return "";
    if (typeof v === "object") return JSON.stringify(v);
    return String(v);
  }

  async function load() {
    let r;
    try {
      r = await Rig.api("/api/runs/" + id);
    } catch (e) {
      Rig.fail(e);
      return;
    }
    const link = document.getElementById("run-campaign-link");
    link.textContent = "campaign " + r.campaign_id;
    link.href = "/campaigns/" + r.campaign_id;
    const status = r.status === "completed" && r.flagged ? "flagged" : r.status;
    document.getElementById("run-summary").textContent =
      r.treatment + " · replicate " + r.replicate + " · attempt " + r.attempt + " · " + status +
      (typeof r.mass_g === "number" ? " · " + Rig.num(r.mass_g, 2) + " g" : "") +
      (r.flag_reasons && r.flag_reasons.length ? " · " + r.flag_reasons.join("; ") : "");
    const exp = document.getElementById("export-csv");
    exp.href = "/api/campaigns/" + r.campaign_id + "/export.csv";
    exp.setAttribute("download", "campaign-" + r.campaign_id + ".csv");
    const cap = document.getElementById("capture-download");
    if (!r.has_capture) {
      cap.removeAttribute("href");
      cap.classList.add("disabled");
      cap.textContent = "no capture";
    }
    document.querySelector("#run-meta tbody").replaceChildren(
      ...Object.keys(r.metadata).map(function (k) {
        return Rig.el("tr", { "data-key": k }, Rig.el("th", { text: k }), Rig.el("td", { text: cell(r.metadata[k]) }));
      })
    );
    const t0 = r.transitions.length ? r.transitions[0].t_unix_s : 0;
    document.querySelector("#run-transitions tbody").replaceChildren(
      ...r.transitions.map(function (t) {
        return Rig.el(
          "tr",
          { "data-seq": t.seq, "data-to": t.to },
          Rig.el("td", { text: String(t.seq) }),
          Rig.el("td", { text: Rig.utc(t.t_unix_s) }),
          Rig.el("td", { class: "num", text: Rig.num(t.t_unix_s - t0, 2) }),
          Rig.el("td", { text: t.from }),
          Rig.el("td", { text: t.to }),
          Rig.el("td", { text: t.reason || "" })
        );
      })
    );
    main.querySelectorAll("figure[data-src]").forEach(Rig.loadPlot);
  }

  document.addEventListener("DOMContentLoaded", function () {
    document.addEventListener("rig-refresh", load);
    load();
  });
})();
