# The multi-machine deployment: API, CPU and GPU workers, Redis (broker) and PostgreSQL.
# Every service reads the same DEMOAT_* settings; blobs live on a shared volume (or an NFS/S3 mount).
# More workers on other machines: run `demoat worker --queues cpu` (or gpu) there with the same
# DEMOAT_DATABASE_URL, DEMOAT_BROKER_URL and a DEMOAT_STORAGE_DIR that points at the same storage.

x-demoat-env: &demoat-env
  DEMOAT_DATABASE_URL: postgresql+psycopg://demoat:${POSTGRES_PASSWORD:-demoat}@postgres:5432/demoat
  DEMOAT_BROKER_URL: redis://redis:6379/0
  DEMOAT_RESULT_BACKEND: redis://redis:6379/1
  DEMOAT_STORAGE_DIR: /data/blobs
  DEMOAT_DATA_DIR: /data
  DEMOAT_SECRET_KEY: ${DEMOAT_SECRET_KEY:?set DEMOAT_SECRET_KEY}
  DEMOAT_PUBLIC_BASE_URL: ${DEMOAT_PUBLIC_BASE_URL:-http://localhost:8000}

services:
  migrate:
    build: .
    image: demoat:latest
    command: ["demoat", "db", "upgrade"]
    environment: *demoat-env
    depends_on:
      postgres:
        condition: service_healthy

  api:
    image: demoat:latest
    command: ["demoat", "api", "--host", "0.0.0.0", "--port", "8000"]
    environment: *demoat-env
    ports: ["8000:8000"]
    volumes: ["blobs:/data"]
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://localhost:8000/api/health"]
      interval: 15s
      timeout: 5s
      retries: 5
      start_period: 20s
    restart: unless-stopped

  worker-cpu:
    image: demoat:latest
    command: ["demoat", "worker", "--queues", "cpu", "--concurrency", "2"]
    environment: *demoat-env
    volumes: ["blobs:/data"]
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "celery", "-A", "workers.celery_app", "inspect", "ping", "-d", "cpu@$$HOSTNAME"]
      interval: 30s
      timeout: 10s
      retries: 3
    restart: unless-stopped

  worker-gpu:
    image: demoat:latest
    command: ["demoat", "worker", "--queues", "gpu", "--concurrency", "1"]
    environment: *demoat-env
    volumes: ["blobs:/data"]
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
    healthcheck:
      test: ["CMD", "celery", "-A", "workers.celery_app", "inspect", "ping", "-d", "gpu@$$HOSTNAME"]
      interval: 30s
      timeout: 10s
      retries: 3
    restart: unless-stopped

  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    volumes: ["redis:/data"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 10s
      timeout: 3s
      retries: 5
    restart: unless-stopped

  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: demoat
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-demoat}
      POSTGRES_DB: demoat
    volumes: ["postgres:/var/lib/postgresql/data"]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U demoat -d demoat"]
      interval: 10s
      timeout: 3s
      retries: 5
    restart: unless-stopped

volumes:
  blobs:
  redis:
  postgres:
