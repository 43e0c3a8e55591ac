"""Reports over finished runs: tables (:mod:`reedrl.reports.report`), rliable statistics
(:mod:`reedrl.reports.stats`), figures and rendering."""
