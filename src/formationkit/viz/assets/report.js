/* formationkit report: sortable tables (click a header; numbers sort as numbers). */
(function () {
  "use strict";
  Array.prototype.forEach.call(document.querySelectorAll("table.fk-sort"), function (table) {
    var heads = table.querySelectorAll("thead th");
    Array.prototype.forEach.call(heads, function (th, col) {
      th.addEventListener("click", function () {
        var body = table.tBodies[0], rows = Array.prototype.slice.call(body.rows);
        var dir = th.getAttribute("data-dir") === "asc" ? -1 : 1;
        Array.prototype.forEach.call(heads, function (h) { h.removeAttribute("data-dir"); });
        th.setAttribute("data-dir", dir === 1 ? "asc" : "desc");
        var text = th.hasAttribute("data-text");
        function key(r) {
          var c = r.cells[col];
          if (!c) return text ? "" : Infinity;
          if (text) return c.textContent;
          var v = c.getAttribute("data-v");
          return v === null ? Infinity : Number(v);
        }
        rows.sort(function (a, b) {
          var x = key(a), y = key(b);
          if (text) return dir * String(x).localeCompare(String(y), undefined, {numeric: true});
          if (!isFinite(x) && !isFinite(y)) return 0;
          if (!isFinite(x)) return 1;
          if (!isFinite(y)) return -1;
          return dir * (x - y);
        });
        rows.forEach(function (r) { body.appendChild(r); });
      });
    });
  });
})();
