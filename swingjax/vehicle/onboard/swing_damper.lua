--[[
  swing_damper.lua: damp the swing of a cable-suspended payload on a multirotor (Copter).

  An EKF per horizontal body axis estimates the periodic disturbance force of the payload from
  the accelerometer alone ([d, d_dot, c, omega]: oscillation, its rate, a bias and the swing
  frequency), and the vehicle is leaned to follow the swing (Taki & Umemoto, "Payload Swing
  Estimation and Damping Without Payload Parameters for Multirotor UAVs"). The correction
  enters through the position controller as a feed-forward acceleration g*tan(angle) in the
  North-East frame (poscontrol:set_posvelaccel_offset), so it works in the modes that run the
  position controller: Auto, Guided, Loiter, Brake.

  The equations are those of swingjax (swingjax/sim/observer.py, swingjax/sim/damper.py), including the
  observer's robustness gates (SWNG_EN_GATE energy gate, SWNG_AMP_GATE amplitude hold/reject,
  SWNG_NIS_GATE NIS-adaptive R, SWNG_NAN_GUARD, SWNG_FRQ_SHARED one frequency for X and Y; all
  off by default, as in swingjax), and the gain schedule (SWNG_KC_MODE 1: the payload mass
  estimated from the hover thrust, swingjax/sim/mass_estimate.py, holds the lean feedback at
  SWNG_G_TGT), and a test runs this file in Lua 5.3 against them, every option on traces where
  it acts (tests/test_applet.py, tests/test_applet_schedule.py). The parameter section between the
  GENERATED markers is written by swingjax.vehicle.applet_docs.sync_applet_docs from the same table as the
  exported .param files. One call stays well inside ArduPilot's budget of SCR_VM_I_COUNT
  (10000) VM instructions: about 4000 with every gate on (tested).

  How to use: copy to the autopilot's scripts/ folder, set SCR_ENABLE 1, reboot, load the
  .param file written by `swingjax export --target applet`, fly in Loiter with SWNG_KC > 0.
  Lua 5.3 only (ArduPilot's, built with 32-bit floats): no 5.4 syntax.
--]]

local SCRIPT_NAME = "swing-damper"
local MAV_SEVERITY = {EMERGENCY=0, ALERT=1, CRITICAL=2, ERROR=3, WARNING=4, NOTICE=5, INFO=6, DEBUG=7}
local RATE_HZ = 100                     -- the observer rate of the paper and of the fork
local UPDATE_MS = 1000 // RATE_HZ
local IDLE_MS = 1000                    -- polling period while SWNG_ENABLE = 0
local ERROR_RETRY_MS = 1000             -- after an error: run again later, do not flood the GCS
local TEXT_INTERVAL_MS = 1000           -- at most one message of a kind per second
local MISSING_WARN_MS = 5000            -- period of the "IMU samples missing" warning
local GRAVITY_MSS = 9.80665             -- ArduPilot AP_Math GRAVITY_MSS (lean <-> accel)
local THRUST_G = 9.7985                 -- [fork] AP_Observer.h local g of the thrust model
local OMEGA_FLOOR = 1e-3                -- rad/s, [fork] guard of the amplitude
local DT_FIRST_MS, DT_MIN_MS, DT_MAX_MS = 10, 1, 50  -- [fork] first dt and dt clamp
local FADE_TIMER_CAP_MS = 3600000       -- the fade timer stops counting after an hour
local TWO_PI = 2.0 * math.pi
local COS_PI_4 = math.cos(math.pi / 4.0)  -- of the Butterworth pole pair
-- Constants of the observer's gates (swingjax/sim/observer.py, from the fork's gated version)
local REJECT_ABOVE_HOLD_N = 1e-3        -- N, F_REJ is used as at least F_HOLD + this
local NIS_RATIO_MAX = 50.0              -- the R inflation NIS / NIS_MAX is clamped to [1, 50]
local PWW_FLOOR = 1e-30                 -- keeps a (theoretical) P_ww = 0 from giving inf / inf
-- Status bits of an axis (log SX, SY): what the gates did with the last sample
local ENERGY_HOLD = 1                   -- energy gate closed: omega held, z := 0
local AMP_HOLD = 2                      -- |z| <= F_HOLD: omega held, z := 0
local AMP_REJECT = 4                    -- |z| >= F_REJ: prediction only
local NIS_INFLATED = 8                  -- NIS > NIS_MAX: R scaled up
local NIS_REJECT = 16                   -- NIS > NIS_MAX * NIS_REJ: prediction only
local LEFT_OUT = 32                     -- |innovation| > INN_MAX: left out of the shared omega
local NAN_RESET = 64                    -- the NaN guard restarted the axis
local OMEGA_HELD = 128                  -- omega held in the prediction (any reason)
-- Copter modes whose position controller applies the offset: Auto, Guided, Loiter, Brake.
local SUPPORTED_MODES = {[3] = true, [4] = true, [5] = true, [17] = true}
local SWITCH_HIGH = 2                   -- RC_Channel:get_aux_switch_pos() of the high position

-- BEGIN GENERATED PARAMETERS (swingjax.vehicle.applet_docs.sync_applet_docs; do not edit by hand)
local PARAM_TABLE_KEY = 167
local PARAM_TABLE_PREFIX = "SWNG_"
assert(param:add_table(PARAM_TABLE_KEY, PARAM_TABLE_PREFIX, 54), "could not add param table")

-- P.NAME: the Parameter object; P_RANGE.NAME: {lo, hi, lo_open} of its documented range
local P = {}
local P_RANGE = {}
local function bind_add_param(name, idx, default_value, lo, hi, lo_open)
    assert(param:add_param(PARAM_TABLE_KEY, idx, name, default_value),
           string.format("could not add param %s", PARAM_TABLE_PREFIX .. name))
    P_RANGE[name] = {lo, hi, lo_open}
    return Parameter(PARAM_TABLE_PREFIX .. name)
end

--[[
  // @Param: SWNG_ENABLE
  // @DisplayName: Swing damper enable
  // @Description: 0: the script does nothing and clears its offset; 1: it estimates the payload swing and, when its switch is on and the vehicle flies in a supported mode (Auto, Guided, Loiter, Brake), injects the correction. With KC = 0 and KC_MODE 0 it only estimates.
  // @Values: 0:Disabled,1:Enabled
  // @User: Standard
--]]
P.ENABLE = bind_add_param("ENABLE", 1, 1, 0, 1, false)

--[[
  // @Param: SWNG_KC
  // @DisplayName: Swing damping gain k_c
  // @Description: Correction angle per unit of estimated swing acceleration: roll = KC*F_y/MASS, pitch = -KC*F_x/MASS. With KC_MODE 1 the gain until a payload is detected. Unit: rad/(m/s/s). Default from [paper] k_c; 0 = passive vehicle.
  // @Range: 0 5
  // @User: Standard
--]]
P.KC = bind_add_param("KC", 2, 0, 0, 5, false)

--[[
  // @Param: SWNG_ANG_MAX
  // @DisplayName: Swing correction angle limit
  // @Description: Limit of each correction angle (roll and pitch). Default from [fork] MAX_CORR_ANG, [paper] Table 2.
  // @Range: 0 1
  // @Units: rad
  // @User: Standard
--]]
P.ANG_MAX = bind_add_param("ANG_MAX", 3, 0.5, 0, 1, true)

--[[
  // @Param: SWNG_PRED_T
  // @DisplayName: Swing force look-ahead time
  // @Description: Force used for the correction: d + PRED_T*d_dot + c (first-order look-ahead). Default from [fork] PRED_TIME.
  // @Range: -1 1
  // @Units: s
  // @User: Standard
--]]
P.PRED_T = bind_add_param("PRED_T", 4, 0, -1, 1, false)

--[[
  // @Param: SWNG_Q_D
  // @DisplayName: Swing EKF process noise of d
  // @Description: Per-step variance added to P of the oscillating force d. Unit: N^2. Default from [fork] EKF_Q_D.
  // @Range: 0 1
  // @User: Advanced
--]]
P.Q_D = bind_add_param("Q_D", 5, 9.536743e-12, 0, 1, false)

--[[
  // @Param: SWNG_Q_DD
  // @DisplayName: Swing EKF process noise of d_dot
  // @Description: Per-step variance added to P of the force rate d_dot. Unit: N^2/s^2. Default from [fork] EKF_Q_DD.
  // @Range: 0 1
  // @User: Advanced
--]]
P.Q_DD = bind_add_param("Q_DD", 6, 2.3841857e-11, 0, 1, false)

--[[
  // @Param: SWNG_Q_C
  // @DisplayName: Swing EKF process noise of c
  // @Description: Per-step variance added to P of the force bias c. Unit: N^2. Default from [fork] EKF_Q_C.
  // @Range: 0 1
  // @User: Advanced
--]]
P.Q_C = bind_add_param("Q_C", 7, 4.7683716e-13, 0, 1, false)

--[[
  // @Param: SWNG_Q_W
  // @DisplayName: Swing EKF process noise of omega
  // @Description: Per-step variance added to P of the swing angular frequency omega (rad/s)^2. Larger: faster but noisier frequency estimate. Unit: (rad/s)^2. Default from [fork] EKF_Q_W, [paper] Table 4.
  // @Range: 0 1
  // @User: Standard
--]]
P.Q_W = bind_add_param("Q_W", 8, 0.0005, 0, 1, false)

--[[
  // @Param: SWNG_R_MEAS
  // @DisplayName: Swing EKF measurement noise
  // @Description: Variance of the measured horizontal disturbance force. Unit: N^2. Default from [fork] EKF_R_MEAS.
  // @Range: 0.0001 1000
  // @User: Advanced
--]]
P.R_MEAS = bind_add_param("R_MEAS", 9, 46, 0.0001, 1000, false)

--[[
  // @Param: SWNG_FRQ_INIT
  // @DisplayName: Swing frequency initial value
  // @Description: Swing frequency the EKF starts from (and keeps when FRQ_EST = 0); sqrt(g/L)/(2 pi) for a cable of length L. Frequencies are in Hz here; the EKF state and the fork's OBS_ parameter are in rad/s. Default from [fork] EKF_W_INIT (0.6 Hz).
  // @Range: 0.1 3
  // @Units: Hz
  // @User: Standard
--]]
P.FRQ_INIT = bind_add_param("FRQ_INIT", 10, 0.59999824, 0.1, 3, false)

--[[
  // @Param: SWNG_FRQ_MIN
  // @DisplayName: Swing frequency lower limit
  // @Description: Lower clamp of the estimated swing frequency (longest cable expected). Frequencies are in Hz here; the EKF state and the fork's OBS_ parameter are in rad/s. Default from [fork] EKF_W_MIN (0.35 Hz).
  // @Range: 0.1 3
  // @Units: Hz
  // @User: Standard
--]]
P.FRQ_MIN = bind_add_param("FRQ_MIN", 11, 0.34999764, 0.1, 3, false)

--[[
  // @Param: SWNG_FRQ_MAX
  // @DisplayName: Swing frequency upper limit
  // @Description: Upper clamp of the estimated swing frequency (shortest cable expected). Frequencies are in Hz here; the EKF state and the fork's OBS_ parameter are in rad/s. Default from [fork] EKF_W_MAX (0.91 Hz).
  // @Range: 0.1 3
  // @Units: Hz
  // @User: Standard
--]]
P.FRQ_MAX = bind_add_param("FRQ_MAX", 12, 0.91004795, 0.1, 3, false)

--[[
  // @Param: SWNG_INN_MAX
  // @DisplayName: Swing EKF innovation limit
  // @Description: Innovations are clipped to +-INN_MAX before the state update (spike rejection). Default from [fork] EKF_INN_MAX.
  // @Range: 0 100
  // @Units: N
  // @User: Standard
--]]
P.INN_MAX = bind_add_param("INN_MAX", 13, 0.7, 0, 100, true)

--[[
  // @Param: SWNG_P0
  // @DisplayName: Swing EKF initial covariance
  // @Description: The EKF starts (and restarts on reset) with P = P0 * I. Default from [fork] P0 = 10 I.
  // @Range: 0 1000
  // @User: Advanced
--]]
P.P0 = bind_add_param("P0", 14, 10, 0, 1000, true)

--[[
  // @Param: SWNG_AMP_FRZ
  // @DisplayName: Swing frequency freeze amplitude
  // @Description: Below this estimated swing amplitude sqrt(d^2+(d_dot/omega)^2) the frequency is not observable and is held. Default from [paper] II-C 'freezing the state update'.
  // @Range: 0 100
  // @Units: N
  // @User: Advanced
--]]
P.AMP_FRZ = bind_add_param("AMP_FRZ", 15, 0.05, 0, 100, false)

--[[
  // @Param: SWNG_FRQ_EST
  // @DisplayName: Swing frequency estimation
  // @Description: 1: the EKF estimates the swing frequency; 0: it is held at FRQ_INIT. Default from [paper] III-C/III-D.
  // @Values: 0:Held at FRQ_INIT,1:Estimated
  // @User: Standard
--]]
P.FRQ_EST = bind_add_param("FRQ_EST", 16, 1, 0, 1, false)

--[[
  // @Param: SWNG_FADE_TH
  // @DisplayName: Swing correction fade threshold
  // @Description: The correction of an axis fades out when its estimated amplitude has stayed below FADE_TH for FADE_DLY. Default from [fork] FADE_TH.
  // @Range: 0 100
  // @Units: N
  // @User: Standard
--]]
P.FADE_TH = bind_add_param("FADE_TH", 17, 1, 0, 100, false)

--[[
  // @Param: SWNG_FADE_DLY
  // @DisplayName: Swing correction fade delay
  // @Description: Time the amplitude must stay below FADE_TH before the correction fades out. Default from [fork] FADE_DLY.
  // @Range: 0 60
  // @Units: s
  // @User: Standard
--]]
P.FADE_DLY = bind_add_param("FADE_DLY", 18, 2, 0, 60, false)

--[[
  // @Param: SWNG_FADE_IN_T
  // @DisplayName: Swing correction fade-in time constant
  // @Description: Time constant of the first-order fade back in. Default from [fork] FADE_IN_T.
  // @Range: 0 10
  // @Units: s
  // @User: Standard
--]]
P.FADE_IN_T = bind_add_param("FADE_IN_T", 19, 0.1, 0, 10, true)

--[[
  // @Param: SWNG_FADE_OUT_T
  // @DisplayName: Swing correction fade-out time constant
  // @Description: Time constant of the first-order fade out. Default from [fork] FADE_OUT_T.
  // @Range: 0 10
  // @Units: s
  // @User: Standard
--]]
P.FADE_OUT_T = bind_add_param("FADE_OUT_T", 20, 1, 0, 10, true)

--[[
  // @Param: SWNG_MASS
  // @DisplayName: Vehicle mass for the swing force
  // @Description: Vehicle mass (without payload): the disturbance force is MASS * accel. Default from [paper] vehicle mass m_Q.
  // @Range: 0 50
  // @Units: kg
  // @User: Standard
--]]
P.MASS = bind_add_param("MASS", 21, 1.4, 0, 50, true)

--[[
  // @Param: SWNG_THR_SCALE
  // @DisplayName: Thrust model scale
  // @Description: Thrust T = (THR_SCALE*u + THR_OFS)*g with u = motors:get_throttle(); only the vertical disturbance force uses it. Default from [fork] AP_Observer.h THRUST_SCALE.
  // @Range: 0 100
  // @Units: kg
  // @User: Advanced
--]]
P.THR_SCALE = bind_add_param("THR_SCALE", 22, 6.3157, 0, 100, false)

--[[
  // @Param: SWNG_THR_OFS
  // @DisplayName: Thrust model offset
  // @Description: See THR_SCALE. Default from [fork] AP_Observer.h THRUST_OFFSET.
  // @Range: -100 100
  // @Units: kg
  // @User: Advanced
--]]
P.THR_OFS = bind_add_param("THR_OFS", 23, -0.9995, -100, 100, false)

--[[
  // @Param: SWNG_RC_EN
  // @DisplayName: Swing correction switch
  // @Description: RCx_OPTION number of the switch that turns the correction on (high position) while the EKF keeps running; 0 = no switch (always on).
  // @Values: 0:None,300:Scripting1,301:Scripting2,302:Scripting3,303:Scripting4,304:Scripting5,305:Scripting6,306:Scripting7,307:Scripting8
  // @User: Standard
--]]
P.RC_EN = bind_add_param("RC_EN", 24, 0, 0, 307, false)

--[[
  // @Param: SWNG_RC_RST
  // @DisplayName: Swing EKF reset switch
  // @Description: RCx_OPTION number of the switch that resets the EKF and the fade when moved to high; 0 = none.
  // @Values: 0:None,300:Scripting1,301:Scripting2,302:Scripting3,303:Scripting4,304:Scripting5,305:Scripting6,306:Scripting7,307:Scripting8
  // @User: Standard
--]]
P.RC_RST = bind_add_param("RC_RST", 25, 0, 0, 307, false)

--[[
  // @Param: SWNG_RESET
  // @DisplayName: Swing EKF reset
  // @Description: Set to 1 to reset the EKF and the fade; the script sets it back to 0.
  // @Values: 0:Run,1:Reset now
  // @User: Standard
--]]
P.RESET = bind_add_param("RESET", 26, 0, 0, 1, false)

--[[
  // @Param: SWNG_EN_GATE
  // @DisplayName: Swing EKF energy gate
  // @Description: 1: while the band power of the measured force says there is no swing (the gate starts closed, opens when the band RMS reaches EN_ON, closes when it falls to EN_OFF), the frequency is held and zeros are fed to the EKF, so d and d_dot decay instead of ringing on. Default from swingjax: off = the paper's EKF ([fork] EKF_EN_GAT code default 1).
  // @Values: 0:Off,1:On
  // @User: Standard
--]]
P.EN_GATE = bind_add_param("EN_GATE", 27, 0, 0, 1, false)

--[[
  // @Param: SWNG_EN_ON
  // @DisplayName: Energy gate open level
  // @Description: The energy gate opens when the band RMS sqrt(EMA((LPF2p(EN_FAST) - LPF2p(EN_SLOW))^2)) of the measured force reaches EN_ON. Default from [fork] EKF_EN_ON.
  // @Range: 0 5
  // @Units: N
  // @User: Advanced
--]]
P.EN_ON = bind_add_param("EN_ON", 28, 0.2, 0, 5, false)

--[[
  // @Param: SWNG_EN_OFF
  // @DisplayName: Energy gate close level
  // @Description: The open energy gate closes when the band RMS falls to EN_OFF (used as min(EN_OFF, EN_ON)). Default from [fork] EKF_EN_OFF (used as min(EN_OFF, EN_ON)).
  // @Range: 0 5
  // @Units: N
  // @User: Advanced
--]]
P.EN_OFF = bind_add_param("EN_OFF", 29, 0.16, 0, 5, false)

--[[
  // @Param: SWNG_EN_TAU
  // @DisplayName: Energy gate time constant
  // @Description: Time constant of the exponential average of the band power. Default from [fork] EKF_EN_TAU (2.0 in other versions).
  // @Range: 0.1 20
  // @Units: s
  // @User: Advanced
--]]
P.EN_TAU = bind_add_param("EN_TAU", 30, 4, 0.1, 20, false)

--[[
  // @Param: SWNG_EN_FAST
  // @DisplayName: Energy band upper edge
  // @Description: Cutoff of the faster of the two 2nd-order Butterworth low-passes (LowPassFilter2p) whose difference is the band. Default from [fork] AP_Observer::init, LPF2p hard-coded.
  // @Range: 0 4
  // @Units: Hz
  // @User: Advanced
--]]
P.EN_FAST = bind_add_param("EN_FAST", 31, 0.8, 0, 4, true)

--[[
  // @Param: SWNG_EN_SLOW
  // @DisplayName: Energy band lower edge
  // @Description: Cutoff of the slower of the two low-passes of the energy band. Default from [fork] AP_Observer::init, LPF2p hard-coded.
  // @Range: 0 4
  // @Units: Hz
  // @User: Advanced
--]]
P.EN_SLOW = bind_add_param("EN_SLOW", 32, 0.25, 0, 4, true)

--[[
  // @Param: SWNG_AMP_GATE
  // @DisplayName: Swing EKF amplitude gate
  // @Description: 1: a sample with |F| <= F_HOLD holds the frequency and is fed to the EKF as 0; a sample with |F| >= F_REJ is not used at all (prediction only). Default from swingjax: off = the paper's EKF ([fork] always on in the fork).
  // @Values: 0:Off,1:On
  // @User: Standard
--]]
P.AMP_GATE = bind_add_param("AMP_GATE", 33, 0, 0, 1, false)

--[[
  // @Param: SWNG_F_HOLD
  // @DisplayName: Amplitude gate hold level
  // @Description: A measured force |F| at or below F_HOLD holds the frequency and is fed as 0. Default from [fork] EKF_FHOLD (worklog 2026-04-14; 0.0 before).
  // @Range: 0 20
  // @Units: N
  // @User: Advanced
--]]
P.F_HOLD = bind_add_param("F_HOLD", 34, 0.1, 0, 20, false)

--[[
  // @Param: SWNG_F_REJ
  // @DisplayName: Amplitude gate reject level
  // @Description: A measured force |F| at or above F_REJ is not used (used as max(F_REJ, F_HOLD + 0.001)). Default from [fork] EKF_FREJ (used as max(F_REJ, F_HOLD + 1e-3)).
  // @Range: 0 50
  // @Units: N
  // @User: Advanced
--]]
P.F_REJ = bind_add_param("F_REJ", 35, 5, 0, 50, false)

--[[
  // @Param: SWNG_NIS_GATE
  // @DisplayName: Swing EKF NIS gate
  // @Description: 1: a sample whose normalised innovation squared NIS = r^2/S exceeds NIS_MAX is weighted down (R scaled by NIS/NIS_MAX, at most 50 times); above NIS_MAX*NIS_REJ it is not used (prediction only). The innovation clip INN_MAX applies either way. Default from swingjax: off = the paper's EKF ([fork] EKF_RB_EN code default 1).
  // @Values: 0:Off,1:On
  // @User: Standard
--]]
P.NIS_GATE = bind_add_param("NIS_GATE", 36, 0, 0, 1, false)

--[[
  // @Param: SWNG_NIS_MAX
  // @DisplayName: NIS gate level
  // @Description: NIS above which the measurement noise R is scaled by NIS/NIS_MAX. Default from [fork] EKF_NIS_MAX.
  // @Range: 0.1 100
  // @User: Advanced
--]]
P.NIS_MAX = bind_add_param("NIS_MAX", 37, 4, 0.1, 100, false)

--[[
  // @Param: SWNG_NIS_REJ
  // @DisplayName: NIS gate reject factor
  // @Description: A sample with NIS above NIS_MAX*NIS_REJ is not used (NIS_REJ below 1 counts as 1). Default from [fork] EKF_RB_NIS.
  // @Range: 1 20
  // @User: Advanced
--]]
P.NIS_REJ = bind_add_param("NIS_REJ", 38, 3, 1, 20, false)

--[[
  // @Param: SWNG_NAN_GUARD
  // @DisplayName: Swing EKF NaN guard
  // @Description: 1: every IMU sample goes to the EKF, and an axis whose state becomes non-finite restarts (d = d_dot = c = 0, P = P0*I) keeping its frequency; the energy gate ignores such a sample. 0: a non-finite sample counts as missing (prediction only), and a non-finite state restarts the whole estimator. Default from swingjax: off = the paper's EKF ([fork] always on in the fork).
  // @Values: 0:Off,1:On
  // @User: Standard
--]]
P.NAN_GUARD = bind_add_param("NAN_GUARD", 39, 0, 0, 1, false)

--[[
  // @Param: SWNG_FRQ_SHARED
  // @DisplayName: Shared swing frequency
  // @Description: 1: one frequency for X and Y (one pendulum): after each step both axes take the 1/variance-weighted mean of the frequencies of the axes that updated theirs; an axis whose innovation exceeds INN_MAX is left out. Default from swingjax: off = the paper's EKF ([fork] the fork has none).
  // @Values: 0:Off,1:On
  // @User: Standard
--]]
P.FRQ_SHARED = bind_add_param("FRQ_SHARED", 40, 0, 0, 1, false)

--[[
  // @Param: SWNG_KC_MODE
  // @DisplayName: Swing gain mode
  // @Description: 0: the gain is KC. 1: the gain is scheduled to hold the lean feedback G = k_c m_L g / MASS at G_TGT, with the payload mass m_L estimated from the hover thrust (THR_SCALE, THR_OFS must fit this vehicle), clipped to [KC_MIN, KC_MAX] and rate limited by KC_RATE, rising only once the estimate has settled (MEST_SETTLE); until a payload is detected the gain is KC clipped the same way. Default from issue 18: 0 fixed, 1 scheduled.
  // @Values: 0:Fixed KC,1:Scheduled from payload mass
  // @User: Standard
--]]
P.KC_MODE = bind_add_param("KC_MODE", 41, 0, 0, 1, false)

--[[
  // @Param: SWNG_G_TGT
  // @DisplayName: Swing lean feedback target
  // @Description: Lean feedback G* the schedule holds: k_c = G_TGT*MASS/(m_L*g) (KC_MODE 1). Default from studies/lean_feedback optimum G 0.26-0.42.
  // @Range: 0 2
  // @User: Standard
--]]
P.G_TGT = bind_add_param("G_TGT", 42, 0.34, 0, 2, false)

--[[
  // @Param: SWNG_KC_MIN
  // @DisplayName: Scheduled gain lower limit
  // @Description: Lower clip of the scheduled k_c (KC_MODE 1); must not exceed KC_MAX. Unit: rad/(m/s/s). Default from [est] lower clip of the scheduled k_c.
  // @Range: 0 5
  // @User: Standard
--]]
P.KC_MIN = bind_add_param("KC_MIN", 43, 0, 0, 5, false)

--[[
  // @Param: SWNG_KC_MAX
  // @DisplayName: Scheduled gain upper limit
  // @Description: Upper clip of the scheduled k_c (KC_MODE 1): a light or missed payload never gets more gain than this. Unit: rad/(m/s/s). Default from [paper] III-D's largest k_c.
  // @Range: 0 5
  // @User: Standard
--]]
P.KC_MAX = bind_add_param("KC_MAX", 44, 0.6, 0, 5, false)

--[[
  // @Param: SWNG_KC_RATE
  // @DisplayName: Scheduled gain rate limit
  // @Description: Largest change of the scheduled k_c per second (KC_MODE 1). Unit: rad/(m/s^2)/s. Default from [est] 0 -> 0.3 in 3 s, slower than the swing.
  // @Range: 0 10
  // @User: Standard
--]]
P.KC_RATE = bind_add_param("KC_RATE", 45, 0.1, 0, 10, true)

--[[
  // @Param: SWNG_MEST_TAU
  // @DisplayName: Payload mass filter time constant
  // @Description: Time constant of the first-order filter over the per-swing-period mass (the first accepted period sets the estimate). Default from [est] about one swing period at L ~ 1 m.
  // @Range: 0 60
  // @Units: s
  // @User: Advanced
--]]
P.MEST_TAU = bind_add_param("MEST_TAU", 46, 2, 0, 60, false)

--[[
  // @Param: SWNG_MEST_THR
  // @DisplayName: Payload mass throttle gate
  // @Description: A sample with motors:get_throttle() below this (spool-up, landed) is not used. Default from [est] below ArduPilot's hover band (MOT_THST_HOVER 0.2-0.8).
  // @Range: 0 1
  // @User: Advanced
--]]
P.MEST_THR = bind_add_param("MEST_THR", 47, 0.2, 0, 1, false)

--[[
  // @Param: SWNG_MEST_TILT
  // @DisplayName: Payload mass tilt gate
  // @Description: A sample with the vehicle tilted more than this is not used. Default from [est] 20 deg.
  // @Range: 0 1.5
  // @Units: rad
  // @User: Advanced
--]]
P.MEST_TILT = bind_add_param("MEST_TILT", 48, 0.35, 0, 1.5, true)

--[[
  // @Param: SWNG_MEST_ACC
  // @DisplayName: Payload mass climb gate
  // @Description: A swing period whose mean vertical acceleration exceeds this (climb, descent) is not used. Default from [est] 5% of g on the period mean.
  // @Range: 0 20
  // @Units: m/s/s
  // @User: Advanced
--]]
P.MEST_ACC = bind_add_param("MEST_ACC", 49, 0.5, 0, 20, true)

--[[
  // @Param: SWNG_MEST_LIFT
  // @DisplayName: Payload detection mass
  // @Description: Below this estimated mass no payload hangs (none, or resting on the ground): the gain is KC. Default from [est] below: no payload hanging (resting or none).
  // @Range: 0 20
  // @Units: kg
  // @User: Advanced
--]]
P.MEST_LIFT = bind_add_param("MEST_LIFT", 50, 0.05, 0, 20, false)

--[[
  // @Param: SWNG_MEST_STALE
  // @DisplayName: Payload mass sample age limit
  // @Description: A sample whose throttle is older than this is not used. The script reads the live throttle each call, so its age is how late the call is beyond the 10 ms schedule (the time without a throttle sample); a nil or non-finite throttle is never used. Default from [est] five 100 Hz samples.
  // @Range: 0 10
  // @Units: s
  // @User: Advanced
--]]
P.MEST_STALE = bind_add_param("MEST_STALE", 51, 0.05, 0, 10, false)

--[[
  // @Param: SWNG_MEST_BAND
  // @DisplayName: Payload mass settled band
  // @Description: A swing period agrees when its mass differs from the estimate before it by at most MEST_BAND + MEST_BAND_R * that estimate. The scheduled gain may rise only after MEST_SETTLE such periods in a row (it may always fall). Default from [est] 4x the logs' payload-off spread between flights 0.005 kg.
  // @Range: 0 20
  // @Units: kg
  // @User: Advanced
--]]
P.MEST_BAND = bind_add_param("MEST_BAND", 52, 0.02, 0, 20, false)

--[[
  // @Param: SWNG_MEST_BAND_R
  // @DisplayName: Payload mass settled band, relative
  // @Description: The part of the settled band proportional to the estimate (see MEST_BAND). Default from [est] the 10 % the estimate's settling is measured in.
  // @Range: 0 10
  // @User: Advanced
--]]
P.MEST_BAND_R = bind_add_param("MEST_BAND_R", 53, 0.1, 0, 10, false)

--[[
  // @Param: SWNG_MEST_SETTLE
  // @DisplayName: Payload mass settled periods
  // @Description: Agreeing swing periods in a row after which the estimate is settled and the scheduled gain may rise towards its target; until then it holds or falls (after a drop the filtered estimate passes through light masses). 0: it may always rise. Unit: periods. Default from [est] two swing periods, ~3 s at L ~ 1 m.
  // @Range: 0 100
  // @User: Advanced
--]]
P.MEST_SETTLE = bind_add_param("MEST_SETTLE", 54, 2, 0, 100, false)
-- END GENERATED PARAMETERS

-- ---------------------------------------------------------------------------------------------
-- state

local est = nil            -- the estimator: {axes = {X, Y}, fade_ms = {}, gain = {}}; nil = start anew
local sched = nil          -- mass estimate and scheduled k_c (new_schedule); kept across EKF resets
local last_ms = nil        -- millis() of the previous estimator step
local offset_set = false   -- we have left a non-zero offset target on the position controller
local last_reset_pos = nil -- previous position of the reset switch (its rising edge resets)
local missing = 0          -- IMU samples missing since the last warning
local last_text_ms = {}
local last_missing_warn_ms = nil

local function send_text(key, severity, text)
    local now = millis()
    local prev = last_text_ms[key]
    if prev == nil or (now - prev):tofloat() >= TEXT_INTERVAL_MS then
        gcs:send_text(severity, SCRIPT_NAME .. ": " .. text)
        last_text_ms[key] = now
    end
end

local function clamp(v, lo, hi)
    if v < lo then return lo elseif v > hi then return hi end
    return v
end

-- false for NaN and +-Inf (x * 0 is NaN exactly for those)
local function finite(v)
    return v * 0.0 == 0.0
end

-- ---------------------------------------------------------------------------------------------
-- parameters

-- All parameters in the units the equations use; nil and a message when one is unusable.
local function read_config()
    for name, range in pairs(P_RANGE) do
        local v = P[name]:get()
        local lo, hi, lo_open = range[1], range[2], range[3]
        if v == nil or not finite(v) or v > hi or (lo_open and v <= lo) or ((not lo_open) and v < lo) then
            return nil, string.format("%s%s = %s outside [%g, %g]", PARAM_TABLE_PREFIX, name, tostring(v), lo, hi)
        end
    end
    local en_on, f_hold, nis_max = P.EN_ON:get(), P.F_HOLD:get(), P.NIS_MAX:get()
    local en_off = math.min(P.EN_OFF:get(), en_on)
    local cfg = {
        kc = P.KC:get(), ang_max = P.ANG_MAX:get(), pred_t = P.PRED_T:get(),
        q_d = P.Q_D:get(), q_dd = P.Q_DD:get(), q_c = P.Q_C:get(), q_w = P.Q_W:get(),
        r_meas = P.R_MEAS:get(),
        w_init = TWO_PI * P.FRQ_INIT:get(), w_min = TWO_PI * P.FRQ_MIN:get(), w_max = TWO_PI * P.FRQ_MAX:get(),
        inn_max = P.INN_MAX:get(), p0 = P.P0:get(), amp_freeze = P.AMP_FRZ:get(),
        freq_online = P.FRQ_EST:get() >= 0.5,
        fade_th = P.FADE_TH:get(), fade_dly_ms = 1000.0 * P.FADE_DLY:get(),
        fade_in = P.FADE_IN_T:get(), fade_out = P.FADE_OUT_T:get(),
        mass = P.MASS:get(), thr_scale = P.THR_SCALE:get(), thr_ofs = P.THR_OFS:get(),
        rc_en = math.floor(P.RC_EN:get() + 0.5), rc_rst = math.floor(P.RC_RST:get() + 0.5),
        -- the gates (flags are on at >= 0.5, as swingjax's)
        gate_energy = P.EN_GATE:get() >= 0.5, en_on_sq = en_on * en_on, en_off_sq = en_off * en_off,
        en_tau = P.EN_TAU:get(), en_fast_hz = P.EN_FAST:get(), en_slow_hz = P.EN_SLOW:get(),
        gate_amp = P.AMP_GATE:get() >= 0.5, f_hold = f_hold,
        f_reject = math.max(P.F_REJ:get(), f_hold + REJECT_ABOVE_HOLD_N),
        gate_nis = P.NIS_GATE:get() >= 0.5, nis_max = nis_max,
        nis_reject = nis_max * math.max(P.NIS_REJ:get(), 1.0),
        gate_nan = P.NAN_GUARD:get() >= 0.5, shared_w = P.FRQ_SHARED:get() >= 0.5,
        -- the gain schedule and its mass estimate (KC_MODE is on above 0.5, as swingjax's)
        kc_mode = P.KC_MODE:get() > 0.5, g_target = P.G_TGT:get(),
        kc_min = P.KC_MIN:get(), kc_max = P.KC_MAX:get(), kc_rate = P.KC_RATE:get(),
        mest_tau = P.MEST_TAU:get(), mest_thr = P.MEST_THR:get(), mest_cos_tilt = math.cos(P.MEST_TILT:get()),
        mest_acc = P.MEST_ACC:get(), mest_lift = P.MEST_LIFT:get(), mest_stale = P.MEST_STALE:get(),
        mest_band = P.MEST_BAND:get(), mest_band_r = P.MEST_BAND_R:get(), mest_settle = P.MEST_SETTLE:get(),
    }
    if not (cfg.w_min < cfg.w_max) then
        return nil, PARAM_TABLE_PREFIX .. "FRQ_MIN must be below " .. PARAM_TABLE_PREFIX .. "FRQ_MAX"
    end
    if not (cfg.kc_min <= cfg.kc_max) then
        return nil, PARAM_TABLE_PREFIX .. "KC_MIN must not exceed " .. PARAM_TABLE_PREFIX .. "KC_MAX"
    end
    return cfg
end

-- ---------------------------------------------------------------------------------------------
-- the EKF of one axis (swingjax/sim/observer.py): x = {d, d_dot, c, omega}, P 4x4 row-major
-- (P[4*i + j + 1], i, j = 0..3), plus the energy-gate state and the status bits of the last step.
--
-- Written for the instruction budget of a script call (SCR_VM_I_COUNT, 10000 Lua VM instructions
-- by default; a call that needs more stops the script): the products with F and with I - K H
-- use their structure (F differs from I in the rows of d and d_dot only, K H = K h^T has rank
-- one) instead of generic 4x4 products. Same equations; the roundings differ from a dense
-- product's by the unit roundoff only.

local T = {}                              -- scratch, reused so the 100 Hz loop allocates nothing
for i = 1, 16 do T[i] = 0.0 end
local PHT, K = {0.0, 0.0, 0.0, 0.0}, {0.0, 0.0, 0.0, 0.0}
-- LowPassFilter2p coefficients {b0, a1, a2} of the energy band's two filters, set per step
local FAST, SLOW = {0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}

local function amplitude(x)
    local w = math.max(x[4], OMEGA_FLOOR)
    local r = x[2] / w
    return math.sqrt(x[1] * x[1] + r * r)
end

local function reset_axis(ax, cfg, omega)
    local x, Pm = ax.x, ax.P
    x[1], x[2], x[3], x[4] = 0.0, 0.0, 0.0, clamp(omega, cfg.w_min, cfg.w_max)
    for i = 1, 16 do Pm[i] = 0.0 end
    for i = 1, 16, 5 do Pm[i] = cfg.p0 end
end

local function new_axis(cfg)
    local ax = {x = {}, P = {}, hold = false, status = 0,
                -- energy gate: delays of the two filters, EMA band power, trust flag
                f1 = 0.0, f2 = 0.0, s1 = 0.0, s2 = 0.0, power = 0.0, trusted = false, started = false}
    reset_axis(ax, cfg, cfg.w_init)
    return ax
end

local function new_estimator(cfg)
    return {axes = {new_axis(cfg), new_axis(cfg)}, fade_ms = {0, 0}, gain = {1.0, 1.0}}
end

-- ArduPilot's LowPassFilter2p (2nd-order Butterworth by bilinear transform) into c = {b0, a1, a2};
-- b1 = 2 b0, b2 = b0.
local function lpf2p(c, cutoff_hz, sample_hz)
    local ohm = math.tan(math.pi / (sample_hz / cutoff_hz))
    local n = 1.0 + 2.0 * COS_PI_4 * ohm + ohm * ohm
    c[1] = ohm * ohm / n
    c[2] = 2.0 * (ohm * ohm - 1.0) / n
    c[3] = (1.0 - 2.0 * COS_PI_4 * ohm + ohm * ohm) / n
end

-- Energy gate state after the sample z: band proxy LPF2p(fast)(z) - LPF2p(slow)(z), its square
-- averaged (EMA, alpha), trust with hysteresis. The filters start in steady state on the first
-- sample (as ArduPilot's), the EMA at that sample's square. With the NaN guard a sample that
-- would make the state non-finite leaves it as it was (the filters would never forget a NaN).
local function energy_gate(ax, z, cfg, alpha)
    local fb0, fa1, fa2 = FAST[1], FAST[2], FAST[3]
    local sb0, sa1, sa2 = SLOW[1], SLOW[2], SLOW[3]
    local f1, f2, s1, s2 = ax.f1, ax.f2, ax.s1, ax.s2
    if not ax.started then
        f1 = z / (4.0 * fb0)
        f2 = f1
        s1 = z / (4.0 * sb0)
        s2 = s1
    end
    local f0 = z - f1 * fa1 - f2 * fa2
    local s0 = z - s1 * sa1 - s2 * sa2
    local band = (fb0 * f0 + 2.0 * fb0 * f1 + fb0 * f2) - (sb0 * s0 + 2.0 * sb0 * s1 + sb0 * s2)
    local power = band * band
    if ax.started and finite(ax.power) then power = alpha * power + (1.0 - alpha) * ax.power end
    local trusted
    if ax.trusted then trusted = power > cfg.en_off_sq else trusted = power >= cfg.en_on_sq end
    if cfg.gate_nan and (z * 0.0 + f0 * 0.0 + f1 * 0.0 + s0 * 0.0 + s1 * 0.0 + power * 0.0) ~= 0.0 then
        return
    end
    ax.f1, ax.f2, ax.s1, ax.s2 = f0, f1, s0, s1
    ax.power, ax.trusted, ax.started = power, trusted, true
end

-- Symplectic-Euler prediction with the exact Jacobian of that map. The frequency is held (no
-- gain, no Q_W) while the swing is too small to observe it, in frozen mode (then its column is
-- also cut from F so its variance does not leak into d and d_dot) or when a gate holds.
local function predict(ax, cfg, dt, gate_hold)
    local x, Pm = ax.x, ax.P
    local hold = gate_hold or (not cfg.freq_online) or amplitude(x) < cfg.amp_freeze
    local d, d_dot, c = x[1], x[2], x[3]
    local w = clamp(x[4], cfg.w_min, cfg.w_max)
    -- F = [[a, dt, 0, e], [b, 1, 0, f], [0, 0, 1, 0], [0, 0, 0, 1]]
    local a, b, e, f = 1.0 - dt * dt * w * w, -dt * w * w, 0.0, 0.0
    if cfg.freq_online then e, f = -2.0 * dt * dt * w * d, -2.0 * dt * w * d end
    local P00, P01, P02, P03 = Pm[1], Pm[2], Pm[3], Pm[4]
    local P11, P12, P13, P22, P23, P33 = Pm[6], Pm[7], Pm[8], Pm[11], Pm[12], Pm[16]
    -- rows d and d_dot of F P (its other rows are P's)
    local r00, r01 = a * P00 + dt * P01 + e * P03, a * P01 + dt * P11 + e * P13
    local r02, r03 = a * P02 + dt * P12 + e * P23, a * P03 + dt * P13 + e * P33
    local r10, r11 = b * P00 + P01 + f * P03, b * P01 + P11 + f * P13
    local r12, r13 = b * P02 + P12 + f * P23, b * P03 + P13 + f * P33
    -- F P F^T + Q, symmetrised (only the d/d_dot entry has two different roundings)
    local q_w = cfg.q_w
    if hold then q_w = 0.0 end
    local n01 = 0.5 * ((b * r00 + r01 + f * r03) + (a * r10 + dt * r11 + e * r13))
    Pm[1] = a * r00 + dt * r01 + e * r03 + cfg.q_d
    Pm[2], Pm[5] = n01, n01
    Pm[3], Pm[9] = r02, r02
    Pm[4], Pm[13] = r03, r03
    Pm[6] = b * r10 + r11 + f * r13 + cfg.q_dd
    Pm[7], Pm[10] = r12, r12
    Pm[8], Pm[14] = r13, r13
    Pm[11] = P22 + cfg.q_c
    Pm[16] = P33 + q_w
    local d_dot_k = d_dot - dt * w * w * d   -- velocity first ...
    x[1] = d + dt * d_dot_k                  -- ... then position with the new velocity
    x[2] = d_dot_k
    x[3] = c
    x[4] = w
    ax.hold = hold
end

-- Measurement update with z [N]: innovation clipped for the state only; the NIS gate (R scaled
-- or the sample skipped); an axis out of the clip range is left out of a shared frequency;
-- Joseph-form covariance with the R actually used (valid for the masked gain of a held
-- frequency). Returns (omega updated by this sample, status bits).
local function update(ax, z, cfg)
    local x, Pm = ax.x, ax.P
    local r_raw = z - (x[1] + x[3])
    local r = clamp(r_raw, -cfg.inn_max, cfg.inn_max)
    for i = 0, 3 do PHT[i + 1] = Pm[4 * i + 1] + Pm[4 * i + 3] end   -- P h, h = (1, 0, 1, 0)
    local hph = PHT[1] + PHT[3]
    local r_eff, status = cfg.r_meas, 0
    if cfg.gate_nis then
        local nis = r_raw * r_raw / (hph + r_eff)   -- unclipped innovation, nominal R
        if nis > cfg.nis_reject then return false, NIS_REJECT end
        if nis > cfg.nis_max then
            r_eff = r_eff * clamp(nis / cfg.nis_max, 1.0, NIS_RATIO_MAX)
            status = NIS_INFLATED
        end
    end
    local hold = ax.hold
    if cfg.shared_w and math.abs(r_raw) > cfg.inn_max then
        hold = true
        status = status | LEFT_OUT
    end
    local S = hph + r_eff
    for i = 1, 4 do K[i] = PHT[i] / S end
    if hold then K[4] = 0.0 end
    for i = 1, 4 do x[i] = x[i] + K[i] * r end
    x[4] = clamp(x[4], cfg.w_min, cfg.w_max)
    -- T = (I - K h^T) P, row i: P_i - K_i (h^T P) = P_i - K_i PHT^T (P symmetric)
    for i = 0, 12, 4 do
        local k = K[i // 4 + 1]
        T[i + 1] = Pm[i + 1] - k * PHT[1]
        T[i + 2] = Pm[i + 2] - k * PHT[2]
        T[i + 3] = Pm[i + 3] - k * PHT[3]
        T[i + 4] = Pm[i + 4] - k * PHT[4]
    end
    -- P = T (I - K h^T)^T + R K K^T: entry (i, j) is T_ij - (T h)_i K_j + R K_i K_j
    for i = 0, 12, 4 do
        local th, k = T[i + 1] + T[i + 3], r_eff * K[i // 4 + 1]
        Pm[i + 1] = T[i + 1] - th * K[1] + k * K[1]
        Pm[i + 2] = T[i + 2] - th * K[2] + k * K[2]
        Pm[i + 3] = T[i + 3] - th * K[3] + k * K[3]
        Pm[i + 4] = T[i + 4] - th * K[4] + k * K[4]
    end
    -- symmetrise: removes the asymmetric rounding of the two products
    for i = 0, 2 do
        for j = i + 1, 3 do
            local u, l = 4 * i + j + 1, 4 * j + i + 1
            local m = 0.5 * (Pm[u] + Pm[l])
            Pm[u], Pm[l] = m, m
        end
    end
    return not hold, status
end

local function axis_finite(ax)
    local x, Pm = ax.x, ax.P
    local s = x[1] * 0.0 + x[2] * 0.0 + x[3] * 0.0 + x[4] * 0.0
    for i = 1, 16 do s = s + Pm[i] * 0.0 end
    return s == 0.0
end

-- One step of one axis with the sample z, in swingjax.sim.observer.step's order: energy gate,
-- amplitude gate, prediction, update, NaN guard. Returns whether z updated omega.
local function observe_axis(ax, z, cfg, dt, alpha)
    local omega_before = ax.x[4]
    energy_gate(ax, z, cfg, alpha)
    local energy_hold = cfg.gate_energy and not ax.trusted
    local abs_z = math.abs(z)
    local amp_hold = cfg.gate_amp and abs_z <= cfg.f_hold
    local reject = cfg.gate_amp and abs_z >= cfg.f_reject
    local zero = energy_hold or amp_hold
    predict(ax, cfg, dt, zero or reject)
    local status, used = 0, false
    if energy_hold then status = ENERGY_HOLD end
    if amp_hold then status = status | AMP_HOLD end
    if reject then
        status = status | AMP_REJECT          -- the prediction stands
    else
        if zero then z = 0.0 end               -- zero injection: d, d_dot decay
        local bits
        used, bits = update(ax, z, cfg)
        status = status | bits
    end
    if cfg.gate_nan and not axis_finite(ax) then
        reset_axis(ax, cfg, omega_before)
        used = false
        status = status | NAN_RESET
    end
    if ax.hold then status = status | OMEGA_HELD end
    ax.status = status
    return used
end

-- One estimator step with the horizontal forces fx, fy [N] (nil: no sample, prediction only).
-- Returns true when the NaN guard reset an axis.
local function observe(est, cfg, dt, fx, fy)
    local a1, a2 = est.axes[1], est.axes[2]
    if fx == nil then
        -- no sample: the gates keep their state (swingjax.sim.observer.predict)
        for _, ax in ipairs(est.axes) do
            predict(ax, cfg, dt, false)
            ax.status = ax.hold and OMEGA_HELD or 0
        end
        return false
    end
    local sample_hz = 1.0 / dt
    lpf2p(FAST, cfg.en_fast_hz, sample_hz)
    lpf2p(SLOW, cfg.en_slow_hz, sample_hz)
    local alpha = 1.0 - math.exp(-dt / cfg.en_tau)
    local used1 = observe_axis(a1, fx, cfg, dt, alpha)
    local used2 = observe_axis(a2, fy, cfg, dt, alpha)
    if cfg.shared_w then
        -- one pendulum, one frequency: the 1/P_ww-weighted mean of the axes that updated omega
        local total, sum = 0.0, 0.0
        if used1 then
            local wt = 1.0 / math.max(a1.P[16], PWW_FLOOR)
            total, sum = total + wt, sum + wt * a1.x[4]
        end
        if used2 then
            local wt = 1.0 / math.max(a2.P[16], PWW_FLOOR)
            total, sum = total + wt, sum + wt * a2.x[4]
        end
        if total > 0.0 then
            local fused = sum / total
            a1.x[4], a2.x[4] = fused, fused
        end
    end
    return (a1.status | a2.status) & NAN_RESET ~= 0
end

-- ---------------------------------------------------------------------------------------------
-- inputs and outputs

-- Horizontal disturbance force F = m * f_IMU (body FRD) [N], nil if no IMU sample, and whether
-- the sample is finite; then the sample itself and the throttle u (nil if none) for the mass
-- estimate. The thrust model T = (THR_SCALE u + THR_OFS) g only enters the vertical force
-- (logged) and the mass estimate.
local function read_force(cfg)
    local thr = motors:get_throttle()
    local acc = ins:get_accel(0)
    if acc == nil then return nil, nil, nil, false, nil, nil, nil, thr end
    local ax, ay, az = acc:x(), acc:y(), acc:z()
    local fz = 0.0 / 0.0
    if thr ~= nil and finite(thr) then
        fz = cfg.mass * az + (cfg.thr_scale * thr + cfg.thr_ofs) * THRUST_G
    end
    return cfg.mass * ax, cfg.mass * ay, fz, finite(ax) and finite(ay) and finite(az), ax, ay, az, thr
end

-- ---------------------------------------------------------------------------------------------
-- the gain schedule (swingjax/sim/mass_estimate.py, swingjax.sim.damper.schedule_step)

local function new_schedule()
    -- period sums of mass and vertical acceleration, samples, time [ms]; filtered mass [kg],
    -- accepted periods, the latest one's mass [kg], those in a row that agreed with the estimate;
    -- k_c (nil until the first step)
    return {sum_kg = 0.0, sum_az = 0.0, n = 0, elapsed_ms = 0, m_est = 0.0, periods = 0,
            m_period = 0.0, agree = 0, kc = nil}
end

-- One sample of the payload mass: the disturbance force m f_IMU + T e_z projected on earth-down
-- (the attitude's third row), over g. A sample is used if it is finite, the throttle is fresh
-- (age_s <= MEST_STALE), at least MEST_THR and the tilt below MEST_TILT; an unused one discards
-- the period being summed. A period of 2 pi / omega whose mean vertical acceleration is within
-- MEST_ACC updates the first-order filter (the first one sets it); it agrees if its mass is within
-- MEST_BAND + MEST_BAND_R * m_est of the estimate before it (the first has nothing to agree with).
local get_quaternion = function() return nil end   -- firmware without the binding: no attitude
if ahrs.get_quaternion ~= nil then get_quaternion = function() return ahrs:get_quaternion() end end

local function mass_step(s, cfg, dt_ms, age_s, thr, ax, ay, az, omega)
    local q = get_quaternion()
    local valid = q ~= nil and ax ~= nil and thr ~= nil
    local mass, a_down = 0.0, 0.0
    if valid then
        local w, x, y, z = q:q1(), q:q2(), q:q3(), q:q4()
        local dx, dy, dz = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)
        local a_proj = dx * ax + dy * ay + dz * az
        mass = (cfg.mass * a_proj + dz * (cfg.thr_scale * thr + cfg.thr_ofs) * THRUST_G) / THRUST_G
        a_down = a_proj + THRUST_G
        valid = finite(mass) and finite(a_down) and finite(omega) and omega > 0.0 and age_s <= cfg.mest_stale
                and thr >= cfg.mest_thr and dz >= cfg.mest_cos_tilt
    end
    if not valid then
        s.sum_kg, s.sum_az, s.n, s.elapsed_ms = 0.0, 0.0, 0, 0
        return
    end
    local n, elapsed_ms = s.n + 1, s.elapsed_ms + dt_ms
    local sum_kg, sum_az = s.sum_kg + mass, s.sum_az + a_down
    if elapsed_ms >= 1000.0 * TWO_PI / omega - 0.5 * dt_ms then
        if math.abs(sum_az / n) <= cfg.mest_acc then
            local m_period = sum_kg / n
            if s.periods > 0 then
                if math.abs(m_period - s.m_est) <= cfg.mest_band + cfg.mest_band_r * math.abs(s.m_est) then
                    s.agree = s.agree + 1
                else
                    s.agree = 0
                end
                local elapsed = elapsed_ms * 0.001
                s.m_est = s.m_est + elapsed / (elapsed + cfg.mest_tau) * (m_period - s.m_est)
            else
                s.agree = 0
                s.m_est = m_period
            end
            s.m_period = m_period
            s.periods = s.periods + 1
        end
        n, elapsed_ms, sum_kg, sum_az = 0, 0, 0.0, 0.0
    end
    s.sum_kg, s.sum_az, s.n, s.elapsed_ms = sum_kg, sum_az, n, elapsed_ms
end

-- The k_c G_TGT MASS / (m_L g) of a mass (KC unless a payload of at least MEST_LIFT is
-- estimated), clipped to [KC_MIN, KC_MAX].
local function kc_target(cfg, m, periods)
    local target = cfg.kc
    if periods > 0 and m >= cfg.mest_lift then
        local t = cfg.g_target * cfg.mass / (math.max(m, 1e-3) * THRUST_G)
        if finite(t) then target = t end
    end
    return clamp(target, cfg.kc_min, cfg.kc_max)
end

-- k_c at most KC_RATE per second: towards the estimate's target once MEST_SETTLE periods in a
-- row agreed with it; until then it may only fall (the safe direction; after a drop the filter
-- walks through light masses, whose gain is high), towards the lower of the targets of the
-- estimate and of the heavier of the estimate and the latest period.
local function schedule_step(s, cfg, dt)
    local target = kc_target(cfg, s.m_est, s.periods)
    local kc = target
    if s.kc ~= nil then
        local goal = target
        if s.agree < cfg.mest_settle then
            goal = math.min(s.kc, target, kc_target(cfg, math.max(s.m_est, s.m_period), s.periods))
        end
        local max_step = cfg.kc_rate * dt
        kc = s.kc + clamp(goal - s.kc, -max_step, max_step)
    end
    s.kc = clamp(kc, cfg.kc_min, cfg.kc_max)
end

local function aux_switch_pos(fn)
    local ch = rc:find_channel_for_option(fn)
    if ch == nil then return nil end
    return ch:get_aux_switch_pos()
end

-- May the correction be injected now? (true) or (false, why not)
local function output_allowed(cfg)
    if not vehicle:get_likely_flying() then return false, "not flying" end
    if not SUPPORTED_MODES[vehicle:get_mode()] then return false, "mode without position control" end
    if cfg.rc_en > 0 then
        if not rc:has_valid_input() then return false, "no RC input" end
        local pos = aux_switch_pos(cfg.rc_en)
        if pos == nil then return false, string.format("no RC channel with option %d", cfg.rc_en) end
        if pos ~= SWITCH_HIGH then return false, "switch off" end
    end
    return true
end

local function clear_offset(reason)
    if offset_set then
        poscontrol:set_posvelaccel_offset(Vector3f(), Vector3f(), Vector3f())
        offset_set = false
        send_text("state", MAV_SEVERITY.INFO, "correction off (" .. reason .. ")")
    end
end

-- North-East acceleration [m/s^2] of the lean correction: nose-down (dtheta < 0) accelerates
-- forward, right roll (dphi > 0) to the right; body forward/right rotated by the yaw.
local function accel_offset_ne(dphi, dtheta, yaw)
    local a_fwd = -GRAVITY_MSS * math.tan(dtheta)
    local a_right = GRAVITY_MSS * math.tan(dphi)
    local cy, sy = math.cos(yaw), math.sin(yaw)
    return cy * a_fwd - sy * a_right, sy * a_fwd + cy * a_right
end

local get_yaw
if ahrs.get_yaw_rad ~= nil then
    get_yaw = function() return ahrs:get_yaw_rad() end
else
    get_yaw = function() return ahrs:get_yaw() end
end

local function reset_requested(cfg)
    local requested = false
    if P.RESET:get() > 0.5 then
        P.RESET:set_and_save(0)   -- saved: a stored 1 would reset at every boot
        requested = true
    end
    local pos = nil
    if cfg.rc_rst > 0 then pos = aux_switch_pos(cfg.rc_rst) end
    if pos == SWITCH_HIGH and last_reset_pos ~= nil and last_reset_pos ~= SWITCH_HIGH then
        requested = true
    end
    last_reset_pos = pos
    return requested
end

-- ---------------------------------------------------------------------------------------------
-- the 100 Hz step

local function update_damper()
    if P.ENABLE:get() < 0.5 then
        clear_offset("disabled")
        est, last_ms, sched = nil, nil, nil
        return IDLE_MS
    end
    local cfg, why = read_config()
    if cfg == nil then
        clear_offset("bad parameter")
        est, last_ms, sched = nil, nil, nil
        send_text("param", MAV_SEVERITY.WARNING, why)
        return UPDATE_MS
    end
    if reset_requested(cfg) then
        est = nil
        send_text("reset", MAV_SEVERITY.INFO, "EKF reset")
    end
    if not arming:is_armed() then
        -- as the fork: the estimate starts afresh at arming
        clear_offset("disarmed")
        est, last_ms, sched = nil, nil, nil
        return UPDATE_MS
    end

    local now = millis()
    local dt_ms, late_ms = DT_FIRST_MS, 0
    if last_ms ~= nil then
        local gap_ms = (now - last_ms):toint()
        dt_ms = clamp(gap_ms, DT_MIN_MS, DT_MAX_MS)
        -- the age of the throttle the script last had: the time without a sample beyond its schedule
        late_ms = math.max(gap_ms - UPDATE_MS, 0)
    end
    last_ms = now
    local dt = dt_ms * 0.001
    if est == nil then est = new_estimator(cfg) end
    if sched == nil then sched = new_schedule() end

    -- EKF: a missing IMU sample leaves the prediction only, and so does a non-finite one
    -- unless the NaN guard is on (then the EKF takes it and the guard answers)
    local fx, fy, fz, sample_finite, acc_x, acc_y, acc_z, thr = read_force(cfg)
    if fx ~= nil and not (sample_finite or cfg.gate_nan) then fx, fy = nil, nil end
    if fx == nil then
        fz = 0.0 / 0.0   -- logged as NaN: the log takes numbers only
        missing = missing + 1
        if last_missing_warn_ms == nil or (now - last_missing_warn_ms):tofloat() >= MISSING_WARN_MS then
            send_text("missing", MAV_SEVERITY.WARNING, string.format("IMU samples missing: %d", missing))
            last_missing_warn_ms, missing = now, 0
        end
    end
    if observe(est, cfg, dt, fx, fy) then
        send_text("guard", MAV_SEVERITY.WARNING, "EKF step not finite: axis restarted, frequency kept")
    end
    local axes = est.axes
    -- payload mass (the swing period from the mean of the two frequencies) and scheduled k_c
    mass_step(sched, cfg, dt_ms, late_ms * 0.001, thr, acc_x, acc_y, acc_z,
              clamp(0.5 * (axes[1].x[4] + axes[2].x[4]), cfg.w_min, cfg.w_max))
    schedule_step(sched, cfg, dt)
    local kc = cfg.kc
    if cfg.kc_mode then kc = sched.kc end
    -- (with the guard on, every axis is finite here already)
    if not cfg.gate_nan and not (axis_finite(axes[1]) and axis_finite(axes[2])) then
        est = nil
        clear_offset("EKF reset")
        send_text("nan", MAV_SEVERITY.WARNING, "EKF not finite, reset")
        return UPDATE_MS
    end

    -- force estimate, fade (X gain scales pitch, Y gain scales roll) and correction
    local force, gain = {}, est.gain
    for i = 1, 2 do
        local x = axes[i].x
        force[i] = x[1] + cfg.pred_t * x[2] + x[3]
        if amplitude(x) < cfg.fade_th then
            est.fade_ms[i] = math.min(est.fade_ms[i] + dt_ms, FADE_TIMER_CAP_MS)
        else
            est.fade_ms[i] = 0
        end
        local target = 1.0
        if est.fade_ms[i] > cfg.fade_dly_ms then target = 0.0 end
        local tau = cfg.fade_out
        if target > gain[i] then tau = cfg.fade_in end
        gain[i] = gain[i] + dt / (dt + tau) * (target - gain[i])
    end
    local allowed, reason = output_allowed(cfg)
    local active = allowed and kc ~= 0.0
    local dphi, dtheta, acc_n, acc_e = 0.0, 0.0, 0.0, 0.0
    if active then
        local scale = kc / cfg.mass
        dphi = clamp(force[2] * gain[2] * scale, -cfg.ang_max, cfg.ang_max)
        dtheta = clamp(-(force[1] * gain[1]) * scale, -cfg.ang_max, cfg.ang_max)
        acc_n, acc_e = accel_offset_ne(dphi, dtheta, get_yaw())
        if not offset_set then send_text("state", MAV_SEVERITY.INFO, "correction on") end
        -- position and velocity offsets stay zero so the offset can never make the vehicle drift
        local accel = Vector3f()   -- (older firmware has no Vector3f(x, y, z))
        accel:x(acc_n)
        accel:y(acc_e)
        poscontrol:set_posvelaccel_offset(Vector3f(), Vector3f(), accel)
        offset_set = true
    else
        clear_offset(reason or "k_c = 0")
    end
    logger:write("SWNG", "FX,FY,FZ,WX,WY,GX,GY,CR,CP,AN,AE,SX,SY", "fffffffffffff",
                 force[1], force[2], fz, axes[1].x[4], axes[2].x[4], gain[1], gain[2],
                 dphi, dtheta, acc_n, acc_e, axes[1].status, axes[2].status)
    -- (a second message: SWNG has the 14 fields a log message takes besides TimeUS)
    local present = 0
    if sched.periods > 0 and sched.m_est >= cfg.mest_lift then present = 1 end
    logger:write("SWNM", "ML,MP,NP,KC", "ffff", sched.m_est, present, sched.periods, kc)
    return UPDATE_MS
end

-- Any error: clear the offset, start the estimate anew, try again in a second.
local function protected_wrapper()
    local ok, res = pcall(update_damper)
    if not ok then
        est, last_ms, sched = nil, nil, nil
        pcall(function() poscontrol:set_posvelaccel_offset(Vector3f(), Vector3f(), Vector3f()) end)
        offset_set = false
        send_text("error", MAV_SEVERITY.ERROR, "error: " .. tostring(res))
        return protected_wrapper, ERROR_RETRY_MS
    end
    return protected_wrapper, res
end

gcs:send_text(MAV_SEVERITY.INFO, string.format("%s: loaded (parameters %s*, table key %d)",
                                               SCRIPT_NAME, PARAM_TABLE_PREFIX, PARAM_TABLE_KEY))
return protected_wrapper, UPDATE_MS
