--[[
  Stand-ins for the ArduPilot scripting bindings swing_damper.lua uses, for tests in a plain
  Lua 5.3 (lupa.lua53). Signatures and behaviour follow ArduPilot's
  libraries/AP_Scripting/docs/docs.lua; where a binding is strict on the vehicle (argument
  counts, parameter table rules, uint32_t time, float32 parameter storage) the stand-in is
  strict too, so a misuse fails here and not in flight.

  The test drives everything through the global table `sim`:
    sim.now_ms                 the clock millis() reads
    sim.accel = {x, y, z}      what ins:get_accel(0) returns (nil: no sample)
    sim.throttle, sim.yaw      motors:get_throttle(), ahrs:get_yaw_rad()
    sim.quat = {w, x, y, z}    what ahrs:get_quaternion() returns (nil: no attitude)
    sim.armed, sim.flying, sim.mode, sim.rc_valid, sim.aux[fn] = switch position
    sim.preset[NAME] = value   parameter values in storage (a loaded .param file)
    sim.fail[name] = true      make binding `name` raise an error
  and reads back sim.params, sim.texts, sim.log (the last logger:write per message name),
  sim.offset_calls and sim.offset (the last set_posvelaccel_offset accel, or nil).

  sim_run(fn) calls the script's update function as ArduPilot's scheduler does, under its
  instruction budget (lua_scripts::run_next_script with SCR_VM_I_COUNT); sim_count(fn, chunk)
  calls it and also counts the VM instructions executed in chunk `chunk` (the script's own: on
  the vehicle the bindings are C and execute no Lua instructions).
--]]

sim = {
    now_ms = 0, accel = nil, throttle = 0.0, yaw = 0.0, quat = {1.0, 0.0, 0.0, 0.0},
    armed = true, flying = true, mode = 5, rc_valid = true, aux = {},
    preset = {}, params = {}, tables = {}, names = {},
    texts = {}, log = {}, offset = nil, offset_calls = 0, fail = {},
    vm_i_count = 10000,   -- SCR_VM_I_COUNT default (AP_Scripting.cpp)
}

-- lua_scripts::hook: once a call has run vm_i_count instructions it raises "Exceeded CPU time"
-- and re-arms itself for every further instruction, so no pcall in the script can swallow it
-- (ArduPilot then stops the script). Here it counts the bindings' instructions too (stricter).
local function overtime_hook()
    debug.sethook(overtime_hook, "", 1)
    error("Exceeded CPU time")
end

function sim_run(fn)
    debug.sethook(overtime_hook, "", sim.vm_i_count)
    local next_fn, delay = fn()
    debug.sethook()
    return next_fn, delay
end

function sim_count(fn, chunk)
    local n, getinfo = 0, debug.getinfo
    debug.sethook(function()
        if getinfo(2, "S").source == chunk then n = n + 1 end
    end, "", 1)
    local next_fn, delay = fn()
    debug.sethook()
    return next_fn, delay, n
end

local function check_fail(name)
    if sim.fail[name] then error("stand-in failure in " .. name) end
end

local function float32(v)
    return (string.unpack("f", string.pack("f", v)))
end

-- uint32_t_ud: millis() on the vehicle is an unsigned 32-bit userdata (Lua integers are 32-bit there)
local U32 = {}
U32.__index = U32
local function u32(v)
    return setmetatable({v = math.floor(v) % 4294967296}, U32)
end
local function u32val(a)
    if getmetatable(a) == U32 then return a.v end
    assert(math.type(a) ~= nil, "uint32_t arithmetic with a non-number")
    return a
end
U32.__sub = function(a, b) return u32(u32val(a) - u32val(b)) end
U32.__add = function(a, b) return u32(u32val(a) + u32val(b)) end
U32.__lt = function(a, b) return u32val(a) < u32val(b) end
U32.__le = function(a, b) return u32val(a) <= u32val(b) end
U32.__eq = function(a, b) return u32val(a) == u32val(b) end
function U32:tofloat() return self.v + 0.0 end
function U32:toint()
    local v = self.v
    if v >= 2147483648 then v = v - 4294967296 end
    return math.tointeger(v)
end
function uint32_t(v) return u32(v or 0) end
function millis() return u32(sim.now_ms) end

-- Vector3f: the no-argument constructor of the bindings, getters/setters per component
local V3 = {}
V3.__index = V3
function Vector3f(...)
    assert(select("#", ...) == 0, "Vector3f() takes no arguments")
    return setmetatable({_x = 0.0, _y = 0.0, _z = 0.0}, V3)
end
function V3:x(v) if v == nil then return self._x end; assert(math.type(v), "x: number"); self._x = v end
function V3:y(v) if v == nil then return self._y end; assert(math.type(v), "y: number"); self._y = v end
function V3:z(v) if v == nil then return self._z end; assert(math.type(v), "z: number"); self._z = v end

-- param / Parameter: script parameter tables as AP_Param stores them (float32)
param = {}
function param:add_table(key, prefix, n)
    assert(math.type(key) == "integer" and key >= 0 and key <= 200, "table key must be 0..200")
    assert(type(prefix) == "string" and math.type(n) == "integer" and n >= 1 and n <= 63, "bad table")
    for k, t in pairs(sim.tables) do
        if k == key or t.prefix == prefix then return false end
    end
    sim.tables[key] = {prefix = prefix, n = n, idx = {}}
    return true
end
function param:add_param(key, idx, name, default)
    local t = sim.tables[key]
    if t == nil or math.type(idx) ~= "integer" or idx < 1 or idx > t.n or t.idx[idx] ~= nil then
        return false
    end
    local full = t.prefix .. name
    if #full > 16 or sim.names[full] or not full:match("^[A-Z][A-Z_0-9]*$") then return false end
    t.idx[idx] = name
    sim.names[full] = true
    local v = sim.preset[full]
    if v == nil then v = default end
    sim.params[full] = float32(v)
    return true
end
function param:get(name) return sim.params[name] end
function param:set(name, v)
    if sim.params[name] == nil then return false end
    sim.params[name] = float32(v)
    return true
end

local ParamObj = {}
ParamObj.__index = ParamObj
function Parameter(name)
    assert(sim.params[name] ~= nil, "Parameter: no parameter " .. tostring(name))
    return setmetatable({name = name}, ParamObj)
end
function ParamObj:get() return sim.params[self.name] end
function ParamObj:set(v) sim.params[self.name] = float32(v); return true end
function ParamObj:set_and_save(v) return self:set(v) end

-- sensors and vehicle state
ins = {}
function ins:get_accel(instance)
    check_fail("ins:get_accel")
    assert(instance == 0, "only IMU 0 in the stand-in")
    if sim.accel == nil then return nil end
    local v = Vector3f()
    v:x(sim.accel[1]); v:y(sim.accel[2]); v:z(sim.accel[3])
    return v
end
motors = {}
function motors:get_throttle() return sim.throttle end
ahrs = {}
function ahrs:get_yaw_rad() return sim.yaw end
-- Quaternion_ud: q1..q4 = w, x, y, z (body to earth NED)
local Quat = {}
Quat.__index = Quat
function Quat:q1() return self[1] end
function Quat:q2() return self[2] end
function Quat:q3() return self[3] end
function Quat:q4() return self[4] end
function ahrs:get_quaternion()
    if sim.quat == nil then return nil end
    return setmetatable({sim.quat[1], sim.quat[2], sim.quat[3], sim.quat[4]}, Quat)
end
arming = {}
function arming:is_armed() return sim.armed end
vehicle = {}
function vehicle:get_likely_flying() return sim.flying end
function vehicle:get_mode() return sim.mode end

-- RC: aux functions map to channels with a switch position (0 low, 1 middle, 2 high)
rc = {}
local Channel = {}
Channel.__index = Channel
function Channel:get_aux_switch_pos() return sim.aux[self.fn] end
function rc:has_valid_input() return sim.rc_valid end
function rc:find_channel_for_option(fn)
    assert(math.type(fn) == "integer", "find_channel_for_option: integer aux function")
    if sim.aux[fn] == nil then return nil end
    return setmetatable({fn = fn}, Channel)
end

-- outputs
poscontrol = {}
function poscontrol:set_posvelaccel_offset(pos, vel, accel)
    check_fail("poscontrol:set_posvelaccel_offset")
    for _, v in ipairs({pos, vel, accel}) do assert(getmetatable(v) == V3, "Vector3f expected") end
    sim.offset_calls = sim.offset_calls + 1
    local zero = true
    for _, v in ipairs({pos, vel, accel}) do
        if v:x() ~= 0 or v:y() ~= 0 or v:z() ~= 0 then zero = false end
    end
    if zero then
        sim.offset = nil
    else
        sim.offset = {pos = {pos:x(), pos:y(), pos:z()}, vel = {vel:x(), vel:y(), vel:z()},
                      accel = {accel:x(), accel:y(), accel:z()}}
    end
    return true
end
gcs = {}
function gcs:send_text(severity, text)
    assert(math.type(severity) == "integer" and severity >= 0 and severity <= 7, "MAV_SEVERITY")
    sim.texts[#sim.texts + 1] = {sim.now_ms, severity, text}
end
logger = {}
function logger:write(name, labels, fmt, ...)
    local n = select("#", ...)
    local keys = {}
    for k in labels:gmatch("[^,]+") do keys[#keys + 1] = k end
    assert(#name <= 4 and #keys == #fmt and n == #fmt, "logger:write: labels/format/values")
    -- AP_Logger_Write: TimeUS is prepended to both (LS_LABELS_SIZE 64, LS_FORMAT_SIZE 16)
    assert(#labels < 57 and #fmt < 15, "logger:write: labels or format too long")
    assert(fmt:match("^f+$"), "logger:write: only float fields in the stand-in")
    local rec = {}
    for i, k in ipairs(keys) do
        local v = select(i, ...)
        assert(math.type(v) ~= nil, "logger:write: field " .. k .. " is not a number")
        rec[k] = v
    end
    sim.log[name] = rec
end
