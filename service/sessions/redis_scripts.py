"""The Lua scripts of the Redis session store: each change of a session is one of these.

Every script reads Redis's own clock (``TIME``), so replicas whose clocks disagree still agree on
the LRU order and on expiry; the key layout and the accounting they keep are described in
``service.sessions.redis_store``.
"""

from __future__ import annotations

# Shared by the scripts. TIME is Redis's clock; string.format('%.0f') writes an integer exactly
# (Lua's own number-to-string keeps 14 digits; microsecond timestamps have 16).
LUA_COMMON = """
local function now_us()
  local t = redis.call('TIME')
  return tonumber(t[1]) * 1000000 + tonumber(t[2])
end
local function num(x) return string.format('%.0f', x) end
-- A session key that exists but is not a hash (a forgery, a bug) is refused, never touched.
local function kind(key) return redis.call('TYPE', key)['ok'] end
-- true for a session hash that holds a state; else what LOAD and PEEK answer: false for no such
-- session, {type} for an entry that is not a hash holding a state.
local function usable(key)
  local t = kind(key)
  if t == 'none' then return false end
  if t ~= 'hash' or redis.call('HEXISTS', key, 'state') == 0 then return {t} end
  return true
end
local function touch(skey, lru, id, ttl_ms, oprefix)
  local now = num(now_us())
  redis.call('HSET', skey, 'last_used', now)
  redis.call('PEXPIRE', skey, ttl_ms)
  redis.call('ZADD', lru, now, id)
  redis.call('PEXPIRE', lru, ttl_ms)
  local owner = redis.call('HGET', skey, 'owner')
  if owner then
    redis.call('ZADD', oprefix .. owner, now, id)
    redis.call('PEXPIRE', oprefix .. owner, ttl_ms)
  end
end
"""

# KEYS: session, lru, owner set (lru again without owner). ARGV: id, state, owner, has_owner,
# ttl_ms, max_sessions, max_owned (-1: none), session-key prefix, owner-key prefix.
# Returns 1 created, 0 id taken, -1 limit reached.
CREATE = (
    LUA_COMMON
    + """
local skey, lru, okey = KEYS[1], KEYS[2], KEYS[3]
local id, state, owner, has_owner = ARGV[1], ARGV[2], ARGV[3], ARGV[4] == '1'
local ttl_ms, max_sessions, max_owned = tonumber(ARGV[5]), tonumber(ARGV[6]), tonumber(ARGV[7])
local sprefix, oprefix = ARGV[8], ARGV[9]
if redis.call('EXISTS', skey) == 1 then
  -- A live 128-bit random id: in practice only this very call, retried after a lost reply.
  if kind(skey) ~= 'hash' then return 0 end
  local old = redis.call('HMGET', skey, 'state', 'owner')
  local same_owner = (has_owner and old[2] == owner) or (not has_owner and not old[2])
  if old[1] == state and same_owner then return 1 end
  return 0
end
local now = now_us()
local dead = '(' .. num(now - ttl_ms * 1000)
redis.call('ZREMRANGEBYSCORE', lru, '-inf', dead)
if max_owned >= 0 then
  local n
  if has_owner then
    redis.call('ZREMRANGEBYSCORE', okey, '-inf', dead)
    n = redis.call('ZCARD', okey)
  else
    n = redis.call('ZCARD', lru)
  end
  if n >= max_owned then return -1 end
end
while redis.call('ZCARD', lru) >= max_sessions do
  local victim = redis.call('ZPOPMIN', lru)[1]
  local vkey, vowner = sprefix .. victim, false
  if kind(vkey) == 'hash' then vowner = redis.call('HGET', vkey, 'owner') end
  redis.call('DEL', vkey)
  if vowner then redis.call('ZREM', oprefix .. vowner, victim) end
end
redis.call('HSET', skey, 'state', state, 'created', num(now), 'last_used', num(now))
if has_owner then
  redis.call('HSET', skey, 'owner', owner)
  redis.call('ZADD', okey, num(now), id)
  redis.call('PEXPIRE', okey, ttl_ms)
end
redis.call('PEXPIRE', skey, ttl_ms)
redis.call('ZADD', lru, num(now), id)
redis.call('PEXPIRE', lru, ttl_ms)
return 1
"""
)

# KEYS: session, lru. ARGV: id, ttl_ms, owner-key prefix. Returns the state, nil for no such
# session, or {type} for an entry that is not a hash holding a state (left untouched).
LOAD = (
    LUA_COMMON
    + """
local u = usable(KEYS[1])
if u ~= true then return u end
touch(KEYS[1], KEYS[2], ARGV[1], ARGV[2], ARGV[3])
return redis.call('HGET', KEYS[1], 'state')
"""
)

# KEYS: session. Returns what LOAD does, touching nothing.
PEEK = (
    LUA_COMMON
    + """
local u = usable(KEYS[1])
if u ~= true then return u end
return redis.call('HGET', KEYS[1], 'state')
"""
)

# KEYS: session. Returns nil for no such session, else {type, owner, created, last_used} (the
# fields nil where absent; only the type for an entry that is not a hash).
INFO = (
    LUA_COMMON
    + """
local t = kind(KEYS[1])
if t == 'none' then return false end
if t ~= 'hash' then return {t} end
local h = redis.call('HMGET', KEYS[1], 'owner', 'created', 'last_used')
return {t, h[1], h[2], h[3]}
"""
)

# KEYS: session, lru, lock. ARGV: id, ttl_ms, owner-key prefix, state, lock token ('': none).
# Returns 1 saved, 0 no such session, -1 the lock is no longer this holder's, -2 the entry is
# not a hash (left as it is).
SAVE = (
    LUA_COMMON
    + """
local t = kind(KEYS[1])
if t == 'none' then return 0 end
if t ~= 'hash' then return -2 end
if ARGV[5] ~= '' and redis.call('GET', KEYS[3]) ~= ARGV[5] then return -1 end
redis.call('HSET', KEYS[1], 'state', ARGV[4])
touch(KEYS[1], KEYS[2], ARGV[1], ARGV[2], ARGV[3])
return 1
"""
)

# KEYS: session, lru. ARGV: id, owner-key prefix. Returns 1 deleted, 0 no such session. Any
# entry goes, whatever it holds: its owner's set is cleaned when it names one.
DELETE = (
    LUA_COMMON
    + """
local owner = false
if kind(KEYS[1]) == 'hash' then owner = redis.call('HGET', KEYS[1], 'owner') end
if redis.call('DEL', KEYS[1]) == 0 then return 0 end
redis.call('ZREM', KEYS[2], ARGV[1])
if owner then redis.call('ZREM', ARGV[2] .. owner, ARGV[1]) end
return 1
"""
)

# KEYS: a set (lru or one owner's). ARGV: ttl_ms, limit, session-key prefix. Returns its live
# members, most recently used first, as flat (id, type, owner, created, last_used) quintuples
# ('' for a field that is absent; the store checks them, and skips an entry that does not read).
LIST = (
    LUA_COMMON
    + """
local live = '(' .. num(now_us() - tonumber(ARGV[1]) * 1000)
local ids = redis.call('ZREVRANGEBYSCORE', KEYS[1], '+inf', live, 'LIMIT', 0, tonumber(ARGV[2]))
local out = {}
for _, id in ipairs(ids) do
  local t = kind(ARGV[3] .. id)
  if t ~= 'none' then
    local h = {'', '', ''}
    if t == 'hash' then h = redis.call('HMGET', ARGV[3] .. id, 'owner', 'created', 'last_used') end
    table.insert(out, id)
    table.insert(out, t)
    table.insert(out, h[1] or '')
    table.insert(out, h[2] or '')
    table.insert(out, h[3] or '')
  end
end
return out
"""
)

# KEYS: a set (lru or one owner's). ARGV: ttl_ms. Returns its live members' count.
COUNT = (
    LUA_COMMON
    + """
redis.call('ZREMRANGEBYSCORE', KEYS[1], '-inf', '(' .. num(now_us() - tonumber(ARGV[1]) * 1000))
return redis.call('ZCARD', KEYS[1])
"""
)
