# ncbf-gym benchmark: agents x filters x lead scenarios x seeds (`ncbf-gym benchmark`).
# Each (agent, filter, scenario) is a cell; each seed is one episode of max_steps steps of
# ncbf_gym/ACC-v0 reset with that seed (v0 ~ U[0, 30] m/s unless the scenario sets v0;
# z0 = 100 m; the random lead and the random agent are seeded by it too).
agents:                        # label -> {name: ncbf_gym.agents.make_agent name, **options}
  idm: {name: idm}             # Intelligent Driver Model, highway-env's constants
  random: {name: random}       # uniform actions in [-1, 1]
  full_throttle: {name: full_throttle}
  paper_qp: {name: paper_qp}   # the paper's NCBF-CLF-QP controller
  ppo: {name: ppo, model: ppo}             # shipped PPO, trained without a filter
  ppo_ncbf: {name: ppo, model: ppo_ncbf}   # shipped PPO, trained behind the default filter
filters:                       # preset names (ncbf_gym.filter.presets), or
  - none                       # label: {preset: name, **SafetyFilterWrapper options}
  - ncbf_paper
  - ncbf_braking               # the former default: NCBF + continuous-time braking guard
  - ncbf                       # the default: implicit NCBF row (soft) below the sampled guard
  - ncbf_explicit: {preset: ncbf_paper, guard: sampled}   # the paper's explicit row instead
  - guard
  - hocbf
  - headway
  - ncbf_declared: {preset: ncbf, lead_decel: 9.81}   # declares 2.5 cd g: emergency_brake too
lead_decel: null               # [m/s^2] the lead every filter declares unless it sets its own
                               # (null: cd g = 3.924 m/s^2, the ego's own braking)
scenarios:                     # label -> {lead: profile name or {name, **overrides}, v0, z0}
  paper: {lead: constant}      # the paper's lead at vf = 13.89 m/s
  brake: {lead: brake}         # hard brake to a stop at 0.9 cd g: within capability
  emergency_brake: {lead: emergency_brake}   # at 2 cd g: beyond the ego's capability
  stop_and_go: {lead: stop_and_go}
  sine: {lead: sine}
  random: {lead: random}
seeds: 20                      # seeds 0..19 (or a list of seeds)
max_steps: 300                 # 30 s at dt = 0.1 s
workers: 2                     # local processes; 1 runs in this process
params: {}                     # ACCParams overrides (e.g. {a0: 12.0})
quick:                         # the reduced grid of --quick (every agent and filter)
  scenarios: [paper, brake, emergency_brake]
  seeds: 2
