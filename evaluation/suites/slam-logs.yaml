suite: slam-logs
description: >
  Every registered SLAM plugin on every real CARMEN log with ground-truth relations in the shared
  data, through the SLAM area's log runner (trenchbot slam) (today: MIT CSAIL, Kümmerle et al. 2009), scored with the relations metric (mean of the
  absolute translation and rotation errors of the relative motions). The Cartographer paper's
  numbers for the same log are the reference. The logs are deterministic: one seed.
task: trenchbot.evaluation.adapters.slam:run_slam_file
axes:
  slam: {plugin: slam, every: true}
  log:
    kind: file
    values:
      mit-csail: {log: "data:slam/mit-csail/mit-csail.clf", relations: "data:slam/mit-csail/mit-csail.relations"}
seeds: [0]
metrics:
  - {name: relations.trans_mean_m, label: relations translation error, unit: m, better: lower}
  - {name: relations.rot_mean_deg, label: relations rotation error, unit: deg, better: lower}
  - {name: relations.trans_std_m, label: translation error std, unit: m}
  - {name: relations.rot_std_deg, label: rotation error std, unit: deg}
  - {name: wall_time_s, label: wall time for the log, unit: s, better: lower}
report: {method: slam, rows: [log]}
paper:  # Hess et al. 2016 (Cartographer), Table II, MIT CSAIL; not our method but the bar to beat
  - {where: {log: mit-csail}, values: {relations.trans_mean_m: 0.0319, relations.rot_mean_deg: 0.369}, source: "Hess et al. 2016 (Cartographer), Table II: the bar, not the paper's method"}
