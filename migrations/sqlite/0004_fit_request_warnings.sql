-- What a fit request asked for that the server did not grant as asked (a
-- time or evaluation budget above the server's cap), as the JSON array of
-- warnings `GET /v1/fits/{id}` shows; NULL when there were none.
ALTER TABLE fits ADD COLUMN request_warnings TEXT;
