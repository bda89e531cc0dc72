--[[
advisor: Slurm job_submit/lua plugin that validates a job's declaration at submission.

It only validates; it changes nothing and asks no service (the admission itself is asked by
PrologSlurmctld when the job is about to start, advisor/integrations/slurm/prolog.py).

The declaration is one token in the job's --comment or --extra (never in --constraint: a node
feature that no node has makes the job unschedulable, so a declaration found there is refused
with the advice to move it):

    advisor:T=2.4,d=0.8[,gpus=N][,min_gpus=N][,knob=pad:<longest period s>][,site=S]
            [,sites=S|S2][,gpu=MODEL][,priority=P]

T is the iteration period [s] (> 0), d the compute duty in (0, 1). The same grammar is read by
advisor/integrations/declaration.py; tests/test_integrations_slurm.py runs both on the same strings.

Install: copy to the directory of slurm.conf as job_submit.lua and set JobSubmitPlugins=lua.

Slurm's interface, from its sources and documentation:
  * slurmctld calls slurm_job_submit(job_desc, part_list, submit_uid) for each submission and
    slurm_job_modify(job_desc, job_rec, part_list, modify_uid) for each update; both must
    exist; the number returned is the submission's error code (slurm.SUCCESS to accept)
    (src/plugins/job_submit/lua/job_submit_lua.c: req_fxns, job_submit(), job_modify()).
  * job_desc.comment, job_desc.extra, job_desc.features (--constraint), job_desc.tres_per_node,
    tres_per_job, tres_per_socket, tres_per_task (--gpus*, --gres) are the request's strings
    (job_submit_lua.c: _get_job_req_field).
  * slurm.log_user(fmt, ...) is slurm.user_msg(string.format(fmt, ...)); the messages are
    joined by newlines and returned to the submitting user (sbatch prints them). In
    slurm_job_modify they are discarded before Slurm 23.02 (job_submit_lua.c: job_modify()),
    so a refused modification is also logged with slurm.log_info.
  * https://slurm.schedmd.com/job_submit_plugins.html ("lua"): the script is reloaded when it
    changes; a broken script is reported and the previous one kept.
--]]

-- Which jobs must declare: "gpu" (jobs that ask for GPUs), "all", or "none" (check only the
-- declarations that are there).
local REQUIRE = "gpu"

local PREFIX = "advisor:"

local KEYS = {
	T = true, d = true, gpus = true, min_gpus = true, knob = true, site = true, sites = true,
	gpu = true, priority = true,
}

-- A decimal number without hex, inf or nan (tonumber alone would take "0x10" and "1e999").
local function decimal(text)
	if text:match("^[+-]?%d+%.?%d*$") or text:match("^[+-]?%d+%.?%d*[eE][+-]?%d+$")
		or text:match("^[+-]?%.%d+$") or text:match("^[+-]?%.%d+[eE][+-]?%d+$") then
		local value = tonumber(text)
		if value ~= nil and value == value and value ~= math.huge and value ~= -math.huge then
			return value
		end
	end
	return nil
end

local function whole(text)
	if text:match("^[+-]?%d+$") then
		return tonumber(text)
	end
	return nil
end

local function name_ok(text)
	return text:match("^[%w_%.%-]+$") ~= nil
end

-- Parse the declaration in one field's text; returns the table of key -> text, or nil and the
-- message naming the field.
local function parse(where, text)
	local tokens = {}
	for token in text:gmatch("advisor:(%S*)") do
		tokens[#tokens + 1] = token
	end
	if #tokens == 0 then
		return nil, string.format("%s: no '%sT=<s>,d=<duty>' declaration", where, PREFIX)
	end
	if #tokens > 1 then
		return nil, string.format("%s: the '%s' declaration is there twice", where, PREFIX)
	end
	local pairs_ = {}
	for item in (tokens[1] .. ","):gmatch("([^,]*),") do
		local key, value = item:match("^([^=]+)=(.+)$")
		if key == nil then
			return nil, string.format("%s: '%s' is not key=value (in %s%s)", where, item, PREFIX,
				tokens[1])
		end
		if pairs_[key] ~= nil then
			return nil, string.format("%s: %s is declared twice", where, key)
		end
		pairs_[key] = value
	end
	for key, _ in pairs(pairs_) do
		if not KEYS[key] then
			return nil, string.format("%s: unknown key '%s' (known: T, d, gpus, min_gpus, knob, "
				.. "site, sites, gpu, priority)", where, key)
		end
	end
	if pairs_.T == nil then
		return nil, string.format("%s: T (iteration period [s]) is missing", where)
	end
	if pairs_.d == nil then
		return nil, string.format("%s: d (compute duty) is missing", where)
	end
	local period = decimal(pairs_.T)
	if period == nil then
		return nil, string.format("%s: T='%s' is not a decimal number", where, pairs_.T)
	end
	if period <= 0 then
		return nil, string.format("%s: T=%s is out of range (a period > 0 s)", where, pairs_.T)
	end
	local duty = decimal(pairs_.d)
	if duty == nil then
		return nil, string.format("%s: d='%s' is not a decimal number", where, pairs_.d)
	end
	if duty <= 0 or duty >= 1 then
		return nil, string.format("%s: d=%s is out of range (a duty in (0, 1))", where, pairs_.d)
	end
	local gpus = nil
	if pairs_.gpus ~= nil then
		gpus = whole(pairs_.gpus)
		if gpus == nil then
			return nil, string.format("%s: gpus='%s' is not a whole number", where, pairs_.gpus)
		end
		if gpus < 1 then
			return nil, string.format("%s: gpus=%s is out of range (at least 1)", where, pairs_.gpus)
		end
	end
	if pairs_.min_gpus ~= nil then
		local m = whole(pairs_.min_gpus)
		if m == nil then
			return nil, string.format("%s: min_gpus='%s' is not a whole number", where,
				pairs_.min_gpus)
		end
		if m < 0 then
			return nil, string.format("%s: min_gpus=%s is out of range (at least 0)", where,
				pairs_.min_gpus)
		end
		if gpus ~= nil and m > gpus then
			return nil, string.format("%s: min_gpus=%d is out of range (at most gpus=%d)", where,
				m, gpus)
		end
	end
	local knob = pairs_.knob or "fixed"
	if knob:sub(1, 4) == "pad:" then
		local longest = decimal(knob:sub(5))
		if longest == nil then
			return nil, string.format("%s: knob='%s' is not a decimal number", where, knob:sub(5))
		end
		if longest < period then
			return nil, string.format("%s: knob=%s is out of range (the longest period must be "
				.. ">= T=%s)", where, knob, pairs_.T)
		end
	elseif knob ~= "fixed" then
		return nil, string.format("%s: knob='%s' is not 'fixed' or 'pad:<longest period s>'",
			where, knob)
	end
	if pairs_.priority ~= nil then
		local p = decimal(pairs_.priority)
		if p == nil then
			return nil, string.format("%s: priority='%s' is not a decimal number", where,
				pairs_.priority)
		end
		if p <= 0 then
			return nil, string.format("%s: priority=%s is out of range (> 0)", where,
				pairs_.priority)
		end
	end
	for _, key in ipairs({ "site", "gpu" }) do
		if pairs_[key] ~= nil and not name_ok(pairs_[key]) then
			return nil, string.format("%s: %s='%s' is not a name (letters, digits, _ . -)", where,
				key, pairs_[key])
		end
	end
	if pairs_.sites ~= nil then
		for s in (pairs_.sites .. "|"):gmatch("([^|,]*)[|,]") do
			if not name_ok(s) then
				return nil, string.format("%s: sites='%s' is not a name (letters, digits, _ . -)",
					where, s)
			end
		end
	end
	return pairs_, nil
end

local function same(a, b)
	for k, v in pairs(a) do
		if b[k] ~= v then
			return false
		end
	end
	for k, v in pairs(b) do
		if a[k] ~= v then
			return false
		end
	end
	return true
end

local function asks_for_gpus(job_desc)
	for _, f in ipairs({ "tres_per_node", "tres_per_job", "tres_per_socket", "tres_per_task" }) do
		local v = job_desc[f]
		if v ~= nil and tostring(v):find("gpu", 1, true) then
			return true
		end
	end
	return false
end

-- The check itself: nil when the job may be submitted, else the message for the user.
-- Exposed as advisor_check for the tests.
function advisor_check(job_desc)
	local features = job_desc.features
	if features ~= nil and (features:find(PREFIX, 1, true) or features:find("T=", 1, true)) then
		return string.format("constraint: the advisor declaration belongs in --comment or --extra, "
			.. "not in --constraint ('%s'): a node feature no node has would leave the job "
			.. "pending for ever", features)
	end
	local found = {}
	for _, where in ipairs({ "comment", "extra" }) do
		local text = job_desc[where]
		if text ~= nil and text:find(PREFIX, 1, true) then
			local decl, err = parse(where, text)
			if err ~= nil then
				return err
			end
			found[#found + 1] = { where = where, decl = decl }
		end
	end
	if #found == 0 then
		if REQUIRE == "all" or (REQUIRE == "gpu" and asks_for_gpus(job_desc)) then
			return string.format("comment/extra: no '%sT=<s>,d=<duty>' declaration; a job with "
				.. "GPUs declares its iteration period and duty, e.g. "
				.. "--comment=%sT=2.4,d=0.8", PREFIX, PREFIX)
		end
		return nil
	end
	if #found == 2 and not same(found[1].decl, found[2].decl) then
		return "comment/extra: the declarations in --comment and --extra differ; give one"
	end
	return nil
end

function slurm_job_submit(job_desc, part_list, submit_uid)
	local err = advisor_check(job_desc)
	if err ~= nil then
		slurm.log_user("advisor: job refused: %s", err)
		slurm.log_info("advisor: refused a job of uid %s: %s", tostring(submit_uid), err)
		return slurm.ERROR
	end
	return slurm.SUCCESS
end

function slurm_job_modify(job_desc, job_rec, part_list, modify_uid)
	-- only a change of the comment, extra or constraint is checked (job_desc holds the changes)
	if job_desc.comment == nil and job_desc.extra == nil and job_desc.features == nil then
		return slurm.SUCCESS
	end
	local err = advisor_check(job_desc)
	if err ~= nil then
		slurm.log_user("advisor: change refused: %s", err)
		slurm.log_info("advisor: refused a change by uid %s: %s", tostring(modify_uid), err)
		return slurm.ERROR
	end
	return slurm.SUCCESS
end

slurm.log_info("advisor: job_submit.lua loaded")
return slurm.SUCCESS
