# The same environment as the README: Python 3.11, ./dmr installs the pinned requirements.
FROM python:3.11-slim-bookworm
WORKDIR /dmr
COPY . /dmr
RUN ./dmr --help >/dev/null
CMD ["./dmr", "launch", "sim"]
