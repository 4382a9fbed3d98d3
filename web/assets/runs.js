// rigd dashboard, runs page: every stored run, newest first.
"use strict";

(function () {
  async function load() {
    try {
      const runs = await Rig.api("/api/runs");
      const rows = runs.map(function (r) {
        const status = r.status === "completed" && r.flagged ? "flagged" : r.status;
        return Rig.el(
          "tr",
          { "data-run-id": r.id, "data-status": r.status, "data-flagged": r.flagged ? "true" : "false" },
          Rig.el("td", {}, Rig.el("a", { href: "/runs/" + r.id, text: String(r.id) })),
          Rig.el("td", {}, Rig.el("a", { href: "/campaigns/" + r.campaign_id, text: String(r.campaign_id) })),
          Rig.el("td", { text: String(r.position + 1) }),
          Rig.el("td", { text: r.treatment }),
          Rig.el("td", { text: String(r.replicate) }),
          Rig.el("td", { text: String(r.attempt) }),
          Rig.el("td", { class: "status", text: status }),
          Rig.el("td", { class: "num", text: Rig.num(r.mass_g, 2) }),
          Rig.el("td", { text: Rig.utc(r.started_unix_s) })
        );
      });
      document.querySelector("#runs-table tbody").replaceChildren(...rows);
    } catch (e) {
      Rig.fail(e);
    }
  }

  document.addEventListener("DOMContentLoaded", function () {
    document.addEventListener("rig-refresh", load);
    load();
    setInterval(load, 5000);
  });
})();
