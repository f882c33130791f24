# mpmscope service image.
#
#   docker build -t mpmscope .
#   docker run -p 8080:8080 -v mpmscope-data:/data mpmscope
#
# Two stages: the toolchain image builds the release binary (dependencies first, in their own
# layer, so that editing the sources does not rebuild them), a slim Debian runs it as an
# unprivileged user with the data directory on a volume.

FROM rust:1-slim-bookworm AS build
# The dashboard (static/) is compiled into the binary: the runtime stage needs the binary alone.
WORKDIR /app

# Dependencies only: a placeholder crate with the real manifest and lock file.
COPY Cargo.toml Cargo.lock ./
RUN mkdir -p src \
    && echo 'fn main() {}' > src/main.rs \
    && touch src/lib.rs \
    && cargo build --release --locked \
    && rm -rf src

COPY src ./src
COPY static ./static
COPY openapi ./openapi
# Newer than the placeholder build, so cargo rebuilds the crate itself.
RUN touch src/main.rs src/lib.rs && cargo build --release --locked

FROM debian:bookworm-slim AS runtime
RUN useradd --system --uid 10001 --home-dir /nonexistent --shell /usr/sbin/nologin mpmscope \
    && mkdir -p /data \
    && chown mpmscope /data
COPY --from=build /app/target/release/mpmscope /usr/local/bin/mpmscope

ENV MPMSCOPE_HOST=0.0.0.0 \
    MPMSCOPE_PORT=8080 \
    MPMSCOPE_DATA=/data \
    RUST_LOG=info
VOLUME ["/data"]
EXPOSE 8080
USER mpmscope
# SIGTERM (docker stop) shuts down gracefully: running jobs finish or are marked failed.
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/mpmscope"]
CMD ["serve"]
