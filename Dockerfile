# One image for every service of the rig; the compose file picks the module to run.
FROM python:3.11-slim
WORKDIR /rig
COPY pyproject.toml README.md ./
COPY common ./common
COPY services ./services
COPY rig ./rig
COPY analysis ./analysis
RUN pip install --no-cache-dir .
# Connection settings come from SC_* environment variables (see common/session.py).
ENV PYTHONUNBUFFERED=1
STOPSIGNAL SIGTERM
