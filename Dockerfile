# One image for the API and the workers; docker-compose.yml picks the command.
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libegl1 libgomp1 curl \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
# torch first, pinned, so the project's range installs nothing more. For a GPU worker image build
# with --build-arg TORCH_SPEC=... naming a CUDA build of torch.
ARG TORCH_SPEC=torch==2.13.0
RUN pip install --no-cache-dir "$TORCH_SPEC"
COPY pyproject.toml README.md ./
COPY server server
COPY workers workers
COPY sim sim
COPY robot robot
COPY web web
COPY migrations migrations
RUN pip install --no-cache-dir -e .
ENV DEMOAT_DATA_DIR=/data
EXPOSE 8000
CMD ["demoat", "api", "--host", "0.0.0.0", "--port", "8000"]
