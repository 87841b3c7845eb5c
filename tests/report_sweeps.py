"""The tiny sweeps behind tests/test_report.py: one per report role, with the shapes of
sweeps/paper/*.toml (same roles, controllers and axes; 1 s flights, few seeds), every one in
batches of ``CHUNK`` flights so that each (law, feedback) compiles once; and a tiny tune run."""

from mfsmc_jax.controllers.pid_design import HOVER_THRUST_Z

DURATION = 1.0
CHUNK = 8
HOVER = """
[scenario.trajectory.z]
steps = []
[scenario.trajectory.phi]
steps = []
[scenario.trajectory.theta]
sines = []
[scenario.trajectory.psi]
ramps = []
"""
MFSMC = '["mfsmc_input", "mfsmc_state"]'
# the PID's altitude channel with the accepted gains (claim (f)'s hover_thrust roles)
ACCEPTED_Z_PID = f"""[scenario.pid.z]
kp = {HOVER_THRUST_Z.kp!r}
ki = {HOVER_THRUST_Z.ki!r}
kd = {HOVER_THRUST_Z.kd!r}"""

# role -> (folder name, sweep config); folder names differ from the roles, so the
# '# paper-claim:' line is what identifies them.
SWEEPS = {
    "pid_offset": f"""
[scenario]
duration = {DURATION}
{HOVER}
[scenario.metrics]
eval_start = 0.5
final_window = 0.5
[sweep]
controllers = ["pid"]
seeds = 2
chunk_size = {CHUNK}
[sweep.grid]
"sensors.gyro_bias_scale" = [0.0, 1.0]
"estimator.cf_tau" = [0.5, 1.0]
""",
    "pid_offset:trajectory": f"""
[scenario]
duration = {DURATION}
[sweep]
controllers = ["pid"]
seeds = 4
seed = 1
chunk_size = {CHUNK}
[sweep.grid]
"sensors.gyro_bias_scale" = [0.0, 1.0]
""",
    "pid_offset:drag": f"""
[scenario]
duration = {DURATION}
{HOVER}
[sweep]
controllers = ["pid"]
seeds = 2
seed = 2
chunk_size = {CHUNK}
[sweep.grid]
"estimator.cf_tau" = [0.5, 1.0]
"plant.kt" = [0.25, 1.0]
""",
    "mfsmc_pair": f"""
[scenario]
duration = {DURATION}
[sweep]
controllers = {MFSMC}
seeds = 8
seed = 3
chunk_size = {CHUNK}
""",
    "mfsmc_offset": f"""
[scenario]
duration = {DURATION}
[sweep]
controllers = {MFSMC}
seeds = 4
seed = 4
chunk_size = {CHUNK}
[sweep.grid]
"sensors.gyro_bias_scale" = [0.0, 1.0]
""",
    "mfsmc_offset:hover": f"""
[scenario]
duration = {DURATION}
{HOVER}
[sweep]
controllers = {MFSMC}
seeds = 4
seed = 5
chunk_size = {CHUNK}
[sweep.grid]
"sensors.gyro_bias_scale" = [0.0, 1.0]
""",
    "lambda:delay": f"""
[scenario]
duration = {DURATION}
[sweep]
controllers = {MFSMC}
seeds = 2
seed = 6
chunk_size = {CHUNK}
[sweep.grid]
"mfsmc.lam" = [1.0, 2.0, 3.0]
"delay.input" = [0.0, 0.003]
""",
    "lambda:noise": f"""
[scenario]
duration = {DURATION}
[sweep]
controllers = {MFSMC}
seeds = 2
seed = 7
chunk_size = {CHUNK}
[sweep.grid]
"mfsmc.lam" = [1.0, 2.0, 3.0]
"sensors.noise_scale" = [0.0, 1.0]
""",
    "lambda:ideal": f"""
[scenario]
duration = {DURATION}
[scenario.sensors]
noise_scale = 0.0
gyro_bias_scale = 0.0
[sweep]
controllers = {MFSMC}
seeds = 2
seed = 8
chunk_size = {CHUNK}
[sweep.grid]
"mfsmc.lam" = [1.0, 2.0, 3.0]
"delay.input" = [0.0, 0.003]
""",
    "hosm": f"""
[scenario]
duration = {DURATION}
[sweep]
controllers = ["hosm"]
seeds = 2
seed = 9
chunk_size = {CHUNK}
[sweep.grid]
"delay.input" = [0.0, 0.003]
"sensors.noise_scale" = [0.0, 1.0]
""",
    "pid_vs_mfsmc": f"""
[scenario]
duration = {DURATION}
[sweep]
controllers = ["pid", "mfsmc_input", "mfsmc_state"]
seeds = 8
seed = 10
chunk_size = {CHUNK}
""",
    "pid_vs_mfsmc:pole_placement": f"""
[scenario]
duration = {DURATION}
[scenario.pid]
design = "pole_placement"
[sweep]
controllers = ["pid"]
seeds = 8
seed = 10
chunk_size = {CHUNK}
""",
    "pid_vs_mfsmc:hover_thrust": f"""
[scenario]
duration = {DURATION}
{ACCEPTED_Z_PID}
[sweep]
controllers = ["pid"]
seeds = 8
seed = 10
chunk_size = {CHUNK}
""",
    "pid_vs_mfsmc:mass": f"""
[scenario]
duration = {DURATION}
[sweep]
controllers = ["pid", "mfsmc_input", "mfsmc_state"]
seeds = 8
seed = 14
chunk_size = {CHUNK}
[sweep.random]
"plant.mass_scale" = {{ uniform = [0.85, 1.2] }}
""",
    "pid_vs_mfsmc:mass-hover_thrust": f"""
[scenario]
duration = {DURATION}
{ACCEPTED_Z_PID}
[sweep]
controllers = ["pid"]
seeds = 8
seed = 14
chunk_size = {CHUNK}
[sweep.random]
"plant.mass_scale" = {{ uniform = [0.85, 1.2] }}
""",
    "fig1": f"""
[scenario]
duration = {DURATION}
[scenario.metrics]
eval_start = 0.5
[sweep]
controllers = ["pid"]
seeds = 4
seed = 11
chunk_size = {CHUNK}
[sweep.grid]
"plant.kt" = [0.25, 1.0]
""",
    "hardware:noise": f"""
[scenario]
duration = {DURATION}
[sweep]
controllers = ["pid", "mfsmc_state"]
seeds = 4
seed = 12
chunk_size = {CHUNK}
[sweep.grid]
"sensors.noise_scale" = [1.0, 10.0]
""",
    "robust:mfsmc_pair.kt": f"""
[scenario]
duration = {DURATION}
[sweep]
controllers = {MFSMC}
seeds = 4
seed = 13
chunk_size = {CHUNK}
[sweep.grid]
"plant.kt" = [0.25, 1.0]
""",
}
# A tiny tune run for claim (f)'s tuning table: batches of 8 flights (population 4 x 2 seeds, and
# 2 gain sets x 4 held-out seeds), the sweeps' kernel size; held-out seed 10 = pid_vs_mfsmc's.
TUNE = f"""
[scenario]
duration = {DURATION}
[sweep]
seeds = 2
seed = 3
[tune]
gains = ["pid.phi.kp", "pid.phi.kd"]
population = 4
holdout_seeds = 4
holdout_seed = 10
"""
TUNE_BUDGET = 4 * 2 * 3
