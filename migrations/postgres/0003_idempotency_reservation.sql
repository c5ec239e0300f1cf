-- Who holds an idempotency key's reservation: a random token per attempt.
-- A reservation older than the server's reservation timeout (a request cut
-- off by a disconnect or a crash) can be taken over by a retry; the token
-- fences the old holder, whose completion then writes nothing.
ALTER TABLE idempotency_keys ADD COLUMN reservation TEXT;
