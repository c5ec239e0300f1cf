# The stickslip service in a container: built in a Rust image, run as a
# non-root user from a slim Debian image, the SQLite database on a volume.
#
#   docker build -t stickslip .
#   docker run --rm -p 8080:8080 -v stickslip-data:/data stickslip
#   docker run --rm -v stickslip-data:/data stickslip token create --lab mylab
#
# The first build compiles every dependency (about 12 minutes on 2 cores).

FROM rust:1-slim-bookworm AS build
WORKDIR /src
COPY . .
# The release binary only; the tests, benches and examples are not built.
RUN cargo build --release --locked -p stickslip-server --bin stickslip \
 && cp target/release/stickslip /usr/local/bin/stickslip \
 && strip /usr/local/bin/stickslip

FROM debian:bookworm-slim
# ca-certificates: a PostgreSQL DATABASE_URL with TLS needs them.
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --home-dir /data --shell /usr/sbin/nologin stickslip \
 && mkdir -p /data && chown stickslip:stickslip /data
COPY --from=build /usr/local/bin/stickslip /usr/local/bin/stickslip
USER stickslip
WORKDIR /data
VOLUME ["/data"]
# Inside a container the service must listen on every interface to be reached.
ENV STICKSLIP_BIND=0.0.0.0:8080 \
    DATABASE_URL=/data/stickslip.sqlite
EXPOSE 8080
ENTRYPOINT ["stickslip"]
CMD ["serve"]
